// OpenVDB's own tools::checkLevelSet, all nine tests (value type, class, uniform voxels,
// background, no active tiles, finite values, active values within the background, inactive
// values at +-background, and the eikonal test: |grad phi|^2 by fifth-order WENO and Godunov's
// norm within [0.5, 1.5] on every active voxel of the zero crossing) on the "surface" grid of
// each .vdb file named on the command line. Prints one line a file; exits 1 when any file
// fails. Built by tests/test_meshing.py where OpenVDB's headers are installed (Debian:
// libopenvdb-dev, libboost-dev).
#include <openvdb/openvdb.h>
#include <openvdb/tools/Diagnostics.h>

#include <iostream>

int main(int argc, char** argv) {
    openvdb::initialize();
    int failed = 0;
    for (int a = 1; a < argc; ++a) {
        openvdb::io::File file(argv[a]);
        file.open();
        auto grid = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("surface"));
        file.close();
        const std::string problem = openvdb::tools::checkLevelSet(*grid, 9);
        std::cout << argv[a] << ": " << (problem.empty() ? "ok" : problem) << "\n";
        failed += !problem.empty();
    }
    return failed ? 1 : 0;
}
