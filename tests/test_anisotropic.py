"""Anisotropic kernels (Yu & Turk 2013, meshing/anisotropic.py) against the isotropic field on
shapes with exact surfaces (tests/anisotropic_measures.py): a jittered sheet two spacings thick
and a resting drop; and the setting's way through `capilla mesh` and the manifest."""

from __future__ import annotations

import json

import numpy as np
import pytest
from anisotropic_measures import D, R, measure_drop, measure_sheet, settings
from test_meshing import eikonal_failures, lattice_sphere, level_set_problems, make_cache, tmesh

from meshing.run import settings_for, settings_id
from meshing.surface import SURFACE_RADIUS, surface_from_particles
from plugin.cli import main

SEEDS = range(4)  # jitters: one sheet's errors swing by 10-20 % from seed to seed


@pytest.fixture(scope="module")
def sheet():
    """Each kernel's errors on four jittered sheets: their mean, and the largest of each."""
    out = {}
    for k in ("isotropic", "anisotropic"):
        runs = [measure_sheet(settings(k), seed) for seed in SEEDS]
        out[k] = {key: float(np.mean([r[key] for r in runs])) for key in runs[0]}
        out[k]["worst"] = {key: max(r[key] for r in runs) for key in runs[0]}
    return out


@pytest.fixture(scope="module")
def drop():
    return {k: measure_drop(settings(k)) for k in ("isotropic", "anisotropic")}


def test_sheet_no_worse_than_isotropic(sheet):
    """Averaged over the seeds, and the worst sheet of each: no error is larger (one seed alone
    may lose on a normal by a tenth of a degree)."""
    iso, ani = sheet["isotropic"], sheet["anisotropic"]
    for key in ("distance_mean", "distance_max", "normal_mean", "normal_max"):
        assert ani[key] <= iso[key], (key, ani, iso)
        assert ani["worst"][key] <= iso["worst"][key], (key, ani, iso)


def test_sheet_within_the_jitter(sheet):
    """The sheet's particles are jittered by up to 0.1 spacing (0.2 r) along its normal: a
    surface following them lies within 0.2 r of the exact face, and tilts by at most two
    neighbours' opposite jitters over a spacing (atan(0.4 r / 2 r), 11.3 degrees)."""
    worst = sheet["anisotropic"]["worst"]
    assert worst["distance_max"] < 0.2
    assert worst["normal_max"] < np.degrees(np.arctan(0.2))


def test_drop_no_worse_on_average_and_within_the_staircase(drop):
    """On a lattice drop the mean errors are no worse; the largest stays within the lattice's
    own staircase (half a spacing, the bound tests/test_meshing.py puts on the isotropic field),
    and the volume within 5 % of the particles' (the isotropic field's bound there)."""
    iso, ani = drop["isotropic"], drop["anisotropic"]
    assert ani["distance_mean"] <= iso["distance_mean"]
    assert ani["normal_mean"] <= iso["normal_mean"]
    assert ani["distance_max"] < (D / 2) / R
    assert abs(ani["volume_ratio"] - 1) < 0.05


def test_drop_is_a_closed_mesh_and_an_exact_narrow_band():
    """The anisotropic field goes through the same band and grids: a closed mesh of genus 0,
    OpenVDB's level-set checks and its eikonal test pass, as tests/test_meshing.py asks of the
    isotropic field; and the same bits at one thread and at two (gathers only)."""
    import numba

    p = lattice_sphere(0.4)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = surface_from_particles(p, np.zeros_like(p), settings("anisotropic"))
    finally:
        numba.set_num_threads(before)
    m = tmesh(one)
    assert m.is_watertight and m.euler_number == 2
    assert level_set_problems(one.surface) == [] and eikonal_failures(one.surface) == 0
    many = surface_from_particles(p, np.zeros_like(p), settings("anisotropic"))
    assert np.array_equal(one.vertices, many.vertices) and np.array_equal(one.faces, many.faces)


def test_lone_particle_is_a_small_ball():
    """A particle without N_eps neighbours keeps the isotropic kernel scaled by k_n (0.5,
    support 2 r): a ball smaller than the isotropic field's (rbar = 1.18 r) and no smaller than
    the particle (about r; a lattice cell's volume would be a ball of 1.24 r)."""
    p = np.array([[0.013, 0.031, 0.007]], np.float32)
    fs = surface_from_particles(p, np.zeros_like(p), settings("anisotropic"))
    rad = np.linalg.norm(fs.vertices - p[0], axis=1) / R
    assert len(fs.faces) > 0 and rad.max() < SURFACE_RADIUS and rad.min() > 0.8
    assert fs.stats["isotropic_particles"] == 1


def test_setting_changes_the_record_and_isotropic_keeps_its_id(tmp_path):
    p = lattice_sphere(0.2)
    cache = make_cache(tmp_path / "c", {1: (p, np.zeros_like(p))})
    iso = settings_for(cache)
    assert "kernel" not in iso.record()  # the record of caches meshed before the setting
    ani = settings_for(cache, kernel="anisotropic")
    assert ani.record()["kernel"] == "anisotropic" and settings_id(ani) != settings_id(iso)
    smoothed = settings_for(cache, kernel="anisotropic", centre_smoothing=0.9)
    assert settings_id(smoothed) != settings_id(ani)


def test_capilla_mesh_kernel_option(tmp_path, capsys):
    p = lattice_sphere(0.2)
    cache = make_cache(tmp_path / "c", {1: (p, np.zeros_like(p))})
    assert main(["mesh", str(cache), "--progress", "none"]) == 0
    meshing = json.loads((cache / "manifest.json").read_text())["meshing"]
    assert "kernel" not in meshing
    assert main(["mesh", str(cache), "--kernel", "anisotropic", "--progress", "none"]) == 0
    meshing = json.loads((cache / "manifest.json").read_text())["meshing"]
    assert meshing["kernel"] == "anisotropic" and meshing["method"] == "yu-turk-2013"
    assert "meshed 1 frame(s), skipped 0" in capsys.readouterr().out  # a new setting re-meshes
    assert main(["mesh", str(cache), "--force", "--progress", "none"]) == 0  # back to isotropic
    meshing = json.loads((cache / "manifest.json").read_text())["meshing"]
    assert "kernel" not in meshing and "anisotropy" not in meshing
    assert meshing["method"] == "zhu-bridson-2005"
    capsys.readouterr()
    assert main(["mesh", str(cache), "--centre-smoothing", "0.5", "--progress", "none"]) == 2
    assert "--kernel anisotropic" in capsys.readouterr().err
    bad = ["mesh", str(cache), "--kernel", "anisotropic", "--centre-smoothing", "2"]
    assert main([*bad, "--progress", "none"]) == 2
    assert "--centre-smoothing 2" in capsys.readouterr().err
