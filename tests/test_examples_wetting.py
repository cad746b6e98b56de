"""The wetting examples do what their heads say: on examples/window_pane the small drops pin and
the large ones slide (their sizes straddle Furmidge's critical size by the model's measured
margin), and examples/leaf's drops roll off. Each bake is the example's own scene run as a user
runs it (`capilla bake --set`), cut to fewer drops and frames: the physics is the scene's."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from baker import scene_io
from baker.cache import Cache
from baker.motion import Motion, euler_xyz_quaternion, quat_matrix

try:
    from tests.conftest import run_capilla
except ImportError:  # pytest's rootdir-relative import when tests/ is not a package
    from conftest import run_capilla

ROOT = Path(__file__).resolve().parents[1]
PANE = ROOT / "examples" / "window_pane" / "scene.toml"
LEAF = ROOT / "examples" / "leaf" / "scene.toml"
G = 9.81  # m/s^2, both scenes' gravity
# The model's critical tilt lies between 0.8 and 1.25 of Furmidge's (docs/method.md, "Wetting":
# pinned at 0.8 alpha_c, sliding at 1.25): in weight over hold, sin(0.8 alpha_c) / sin(alpha_c) and
# sin(1.25 alpha_c) / sin(alpha_c) at its alpha_c = 14 degrees.
PINS_BELOW = math.sin(math.radians(0.8 * 14.0)) / math.sin(math.radians(14.0))  # 0.80
SLIDES_ABOVE = math.sin(math.radians(1.25 * 14.0)) / math.sin(math.radians(14.0))  # 1.24
# tests/test_wetting.py's tilted drop: held is under 0.1 spacings in two capillary times, sliding
# over 1 spacing in two, so 0.05 and 0.5 spacings per capillary time of the drop.
HELD_RATE, SLID_RATE = 0.05, 0.5


def _doc(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _pane(doc: dict) -> dict:
    (pane,) = doc["boundary"]
    return pane


def _tilt(board: dict) -> float:
    """Radians: the board's top face from the horizontal (its normal's angle from +z) at its one
    keyframe's rotation."""
    rotation = quat_matrix(euler_xyz_quaternion(board["keyframe"][0]["rotation_euler"]))
    return math.acos(rotation[2, 2])


def _tilt_and_hold(doc: dict) -> tuple[float, float, float, float]:
    """(alpha, theta_A, theta_R in radians, sigma (cos theta_R - cos theta_A) in N/m)."""
    pane = _pane(doc)
    alpha = _tilt(pane)
    half = 0.5 * pane["contact_angle_hysteresis"]
    advancing = math.radians(pane["contact_angle"] + half)
    receding = math.radians(pane["contact_angle"] - half)
    sigma = doc["fluid"]["surface_tension"]["sigma"]
    return alpha, advancing, receding, sigma * (math.cos(receding) - math.cos(advancing))


def _weight_over_hold(radius: float, theta: float, alpha: float, hold: float) -> float:
    """Furmidge (1962): a drop of `radius` (as a sphere) set as a spherical cap of contact angle
    theta: m g sin(alpha) / (w sigma (cos theta_R - cos theta_A)), w = 2 a its base's width."""
    volume = 4 / 3 * math.pi * radius**3
    c = math.cos(theta)
    cap_radius = (3 * volume / (math.pi * (2 - 3 * c + c**3))) ** (1 / 3)
    width = 2 * cap_radius * math.sin(theta)
    return 1000.0 * volume * G * math.sin(alpha) / (width * hold)


def _critical_radius(doc: dict) -> float:
    """The radius whose weight equals its hold at the pane's contact angle."""
    alpha, _, _, hold = _tilt_and_hold(doc)
    theta = math.radians(_pane(doc)["contact_angle"])
    # weight / hold grows as radius^2 at a fixed shape
    return 1e-3 / math.sqrt(_weight_over_hold(1e-3, theta, alpha, hold))


def test_window_pane_drops_straddle_furmidges_size():
    """Every small drop pins even as a cap at theta_A (the narrowest base, the weakest hold);
    every large one slides even as a cap at theta_R (the widest base, the strongest)."""
    doc = _doc(PANE)
    alpha, advancing, receding, hold = _tilt_and_hold(doc)
    critical = _critical_radius(doc)
    small = [s for s in doc["fluid"]["source"] if s["radius"] < critical]
    large = [s for s in doc["fluid"]["source"] if s["radius"] > critical]
    assert len(small) >= 2 and len(large) >= 2
    for s in small:
        assert _weight_over_hold(s["radius"], advancing, alpha, hold) < PINS_BELOW, s
    for s in large:
        assert _weight_over_hold(s["radius"], receding, alpha, hold) > SLIDES_ABOVE, s


def _bake(tmp_path: Path, scene: Path, sources: list[dict], last_frame: int) -> Cache:
    """The example baked with only `sources`, frames 1..last_frame."""

    def inline(s: dict) -> str:
        centre = ", ".join(repr(float(v)) for v in s["center"])
        return f"{{shape = 'sphere', center = [{centre}], radius = {s['radius']!r}}}"

    listed = ", ".join(inline(s) for s in sources)
    cache = tmp_path / "cache"
    done = run_capilla(
        "bake", str(scene), "--cache", str(cache), "--threads", "1", "--progress", "none",
        "--set", f"fluid.source=[{listed}]", "--set", f"scene.frames=[1, {last_frame}]",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return Cache(cache)


def _down_slope(cache: Cache, frame: int) -> dict[int, np.ndarray]:
    """Each source's particles in the board's own space at `frame`, its x turned (if need be)
    so that +x runs down the slope."""
    keys = [SimpleNamespace(**k) for k in _pane(cache.manifest().scene)["keyframe"]]
    rotation = Motion.from_keyframes(keys).pose(0.0).rotation
    p = cache.read_frame(frame)
    own = np.asarray(p["position"], np.float64) @ rotation  # x = R^T world, row by row
    own[:, 0] *= _downhill(rotation)
    source = np.asarray(p["source"])
    return {int(k): own[source == k] for k in np.unique(source)}


def _downhill(rotation: np.ndarray) -> float:
    """+1 where the board's own +x runs down the slope (its world z falls along it), else -1."""
    return 1.0 if rotation[2, 0] < 0 else -1.0


def _capillary_time(radius: float, sigma: float) -> float:
    return math.sqrt(1000.0 * radius**3 / sigma)


@pytest.mark.slow
def test_window_pane_small_drop_pins_and_large_one_slides(tmp_path):
    """The largest small drop and the smallest large one, alone on the example's pane for 0.1 s:
    landed by frame 4 (the small one slides a couple of mm as its base forms), then measured
    over frames 4-6 (40 ms: 7.7 of the small drop's capillary times, 3.2 of the large one's)."""
    doc = _doc(PANE)
    critical = _critical_radius(doc)
    sources = doc["fluid"]["source"]
    small = max((s for s in sources if s["radius"] < critical), key=lambda s: s["radius"])
    large = min((s for s in sources if s["radius"] > critical), key=lambda s: s["radius"])
    cache = _bake(tmp_path, PANE, [small, large], 6)
    spacing = 2 * doc["fluid"]["particle_radius"]
    sigma = doc["fluid"]["surface_tension"]["sigma"]
    t = (6 - 4) / doc["scene"]["fps"]
    before, after = _down_slope(cache, 4), _down_slope(cache, 6)
    moved = [(after[k][:, 0].mean() - before[k][:, 0].mean()) / spacing for k in (0, 1)]
    rate = [
        moved[k] / (t / _capillary_time(s["radius"], sigma)) for k, s in enumerate([small, large])
    ]
    assert abs(rate[0]) < HELD_RATE, (moved, rate)
    assert rate[1] > SLID_RATE, (moved, rate)


def test_leaf_drops_roll_off(tmp_path):
    """The leaf's smallest drop (the others, heavier, roll at least as readily: nothing holds a
    drop on a board without hysteresis), alone on the leaf, set 3 mm downhill of the board's
    centre (7 mm from its lower edge): it runs down the 20-degree board, and within 0.15 s
    every particle has left the board (the domain's floor removes them as they fall). A body
    rolling at 5/7 g sin(alpha) covers those 7 mm in 0.076 s, sliding at g sin(alpha) in
    0.064 s: twice that is allowed for the drop's own rocking and viscous loss; and by 0.04 s it
    has gone at least half of the rolling body's 5/7 g sin(alpha) t^2 / 2 (1.9 mm): moving off,
    not held."""
    doc = _doc(LEAF)
    smallest = min(doc["fluid"]["source"], key=lambda s: s["radius"])
    last = 1 + round(0.15 * doc["scene"]["fps"])
    cache = _bake(tmp_path, LEAF, [smallest], last)
    board = _pane(doc)
    keys = [SimpleNamespace(**k) for k in _pane(cache.manifest().scene)["keyframe"]]
    downhill = _downhill(Motion.from_keyframes(keys).pose(0.0).rotation)
    edge = board["max"][0] if downhill > 0 else -board["min"][0]
    start = _down_slope(cache, 1)[0]
    assert (
        len(start)
        > 0.9 * 4 / 3 * math.pi * (smallest["radius"] / (2 * doc["fluid"]["particle_radius"])) ** 3
    )
    mid = _down_slope(cache, 1 + round(0.04 * doc["scene"]["fps"]))[0]
    alpha = _tilt(board)
    rolled = 5 / 7 * G * math.sin(alpha) * 0.04**2 / 2
    assert mid[:, 0].mean() - start[:, 0].mean() > 0.5 * rolled
    left = _down_slope(cache, last).get(0, np.zeros((0, 3)))
    on_board = left[(left[:, 0] < edge) & (left[:, 2] > board["min"][2])]
    assert not len(on_board), f"{len(on_board)} of the drop's particles still on the leaf"


def test_a_wetting_scene_validates_again_from_its_resolved_dump():
    """The bake re-reads the resolved scene (its input paths put back): the adhesion that a
    contact angle sets stays out of the dump, which would otherwise refuse both keys at once."""
    for path in (PANE, LEAF):
        scene, _ = scene_io.load(path)
        dumped = scene.model_dump(mode="json")
        assert "adhesion" not in dumped["boundary"][0]
        again = scene_io.validate(dumped)
        assert scene_io.scene_sha256(again) == scene_io.scene_sha256(scene)
