#!/bin/sh
# The pictures of the two meshing kernels in docs/method.md ("Meshing"): one frame of a splash,
# meshed with the isotropic kernel and then with the anisotropic one, rendered by
# `capilla preview`. The splash is examples/drop_on_board's drop (515 particles at r = 5 cm)
# thrown down at 5 m/s with a quarter of its surface tension, 0.125 s after it was let go (a few
# seconds of bake and meshing on 2 cores). Run from the repository root after `make setup`:
# sh docs/images/make_kernel_images.sh. The cache goes to build/images/; only the PNGs are kept.
set -e
CAPILLA=${CAPILLA:-.venv/bin/capilla}
OUT=build/images/kernel_splash
FRAME=4
rm -rf "$OUT"
mkdir -p build/images
"$CAPILLA" bake examples/drop_on_board/scene.toml --cache "$OUT" --frames "1:$FRAME" \
    --progress none --set "fluid.source[0].velocity=[0,0,-5]" \
    --set fluid.surface_tension.cohesion=1 --set fluid.surface_tension.curvature=1
# The same cache twice: a changed kernel re-meshes the frame (the manifest's meshing record).
for kernel in isotropic anisotropic; do
    "$CAPILLA" mesh "$OUT" --frames "$FRAME" --kernel "$kernel" --progress none
    "$CAPILLA" preview "$OUT" --frame "$FRAME" --size 480x320 --show surface \
        -o "docs/images/kernel_$kernel.png" --progress none
done
