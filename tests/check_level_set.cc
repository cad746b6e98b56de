// OpenVDB's own tools::checkLevelSet (tests 1 to 8: value type, class, uniform voxels,
// background, no active tiles, finite values, active values within the background, inactive
// values at +-background) on the "surface" grid of each .vdb file named on the command line.
// Prints one line a file; exits 1 when any file fails. Built by tests/test_meshing.py where
// OpenVDB's headers are installed (Debian: libopenvdb-dev, libboost-dev).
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
        const std::string problem = openvdb::tools::checkLevelSet(*grid, 8);
        std::cout << argv[a] << ": " << (problem.empty() ? "ok" : problem) << "\n";
        failed += !problem.empty();
    }
    return failed ? 1 : 0;
}
