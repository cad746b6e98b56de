#!/bin/sh
# The README's pictures of surface tension and particle size: small bakes of a block of liquid in
# zero gravity, meshed and rendered by `capilla preview`. Run from the repository root after
# `make setup`: sh docs/images/make_images.sh (a few minutes on 2 cores). Caches go to
# build/images/; only the PNGs are kept, in docs/images/.
set -e
CAPILLA=${CAPILLA:-.venv/bin/capilla}
OUT=build/images
mkdir -p "$OUT"

shot() {  # NAME FRAME SCENE --set ...
    name=$1 frame=$2 scene=$3
    shift 3
    rm -rf "$OUT/$name"
    "$CAPILLA" bake "$scene" --cache "$OUT/$name" --frames "1:$frame" --progress none "$@"
    "$CAPILLA" mesh "$OUT/$name" --frames "$frame" --progress none
    "$CAPILLA" preview "$OUT/$name" --frame "$frame" --size 320x240 --show surface \
        -o "docs/images/$name.png" --progress none
}

# Akinci's coefficients: the same metre-sized block (768 particles at r = 5 cm), half a second.
BLOCK=examples/cube_to_sphere/scene.toml
shot coefficients_0 12 $BLOCK --set scene.frames=[1,12] \
    --set fluid.surface_tension.cohesion=0 --set fluid.surface_tension.curvature=0
shot coefficients_2 12 $BLOCK --set scene.frames=[1,12]
shot coefficients_2_r25mm 12 $BLOCK --set scene.frames=[1,12] --set fluid.particle_radius=0.025

# sigma in N/m: a 3 x 2 x 2 mm block of water (rho0 1000), 5 ms after it was let go.
WATER=docs/images/water_block.toml
shot sigma_0072 6 $WATER --set fluid.surface_tension.sigma=0.072
shot sigma_0018 6 $WATER --set fluid.surface_tension.sigma=0.018
shot sigma_0072_r62um 6 $WATER --set fluid.surface_tension.sigma=0.072 \
    --set fluid.particle_radius=6.25e-5
