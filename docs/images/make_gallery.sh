#!/bin/sh
# The README's gallery ("Examples", "Gallery"): one `capilla preview` picture of each example,
# docs/images/gallery_<example>.png, 480x300 (under 150 KB each). Each scene is baked as it is up
# to the frame shown, that frame meshed and rendered (the surface, with the colliders at the
# frame's pose); the window pane's colliders are coloured by their wetness map (--wetness).
# dam_break and spoon are baked at a coarser particle size for the picture only (--set, named in
# the README's caption): at their own sizes they are 152K and 43K particles, minutes to hours on
# a laptop. Run from the repository root after `make setup`: sh docs/images/make_gallery.sh
# [EXAMPLE ...] (default: all). Caches go to build/gallery/; only the PNGs are kept (its cost:
# bench/RESULTS.md, "The README's gallery").
set -e
CAPILLA=${CAPILLA:-.venv/bin/capilla}
OUT=build/gallery
SIZE=480x300
mkdir -p "$OUT"

# shot EXAMPLE SCENE FRAME [capilla preview flags] [-- capilla bake flags]
shot() {
    name=$1 scene=$2 frame=$3
    shift 3
    view=""
    while [ $# -gt 0 ] && [ "$1" != "--" ]; do
        view="$view $1"
        shift
    done
    [ "${1:-}" = "--" ] && shift
    cache="$OUT/$name"
    rm -rf "$cache"
    "$CAPILLA" bake "$scene" --cache "$cache" --frames "1:$frame" --threads 1 --progress none "$@"
    "$CAPILLA" mesh "$cache" --frames "$frame" --progress none
    # shellcheck disable=SC2086  # $view is a list of flags
    "$CAPILLA" preview "$cache" --frame "$frame" --size "$SIZE" $view \
        -o "docs/images/gallery_$name.png" --progress none
}

want() {
    [ -z "$ONLY" ] && return 0
    case " $ONLY " in *" $1 "*) return 0 ;; esac
    return 1
}
ONLY="$*"

want window_pane && shot window_pane examples/window_pane/scene.toml 7 --wetness
want leaf && shot leaf examples/leaf/scene.toml 5
want drop_on_board && shot drop_on_board examples/drop_on_board/scene.toml 24
want cube_to_sphere && shot cube_to_sphere examples/cube_to_sphere/scene.toml 12
want tap_drip && shot tap_drip examples/tap_drip/scene.toml 24
want dam_break && shot dam_break examples/dam_break/scene.toml 16 \
    -- --set fluid.particle_radius=0.1
want spoon && shot spoon examples/spoon/scene.toml 16 \
    -- --set fluid.particle_radius=0.0025
exit 0
