import json

import numpy as np
import pytest
from PIL import Image

from clog import ca, dem
from clog.outcomes import JAMMED, UNSTABLE
from clog.pipeline.errors import ClogError
from clog.pipeline.show import ca_frames, dem_frames, read_xyz, same_realization, show
from clog.pipeline.sweep import seeding_key
from clog.rng import point_key, realization_seeds

SHORT = dict(n_grains=40, t_settle=2.0, t_max=10.0, jam_window=2.0, t_remaining=3.0)
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def dem_show(tmp_path_factory):
    out = tmp_path_factory.mktemp("show")
    return show("dem", 1.5, 0.1, 1, out, r=0, frames=12, **SHORT)


def test_dem_show_writes_pictures_animation_and_trajectory(dem_show):
    assert set(dem_show) == {"start", "open", "end", "gif", "xyz", "json"}
    for key in ("start", "open", "end"):
        assert dem_show[key].read_bytes()[:8] == PNG
    assert dem_show["start"].name == "dem_D1.5_mu0.1_seed1_r0_start.png"
    info = json.loads(dem_show["json"].read_text())
    assert info["replay_matches_realization"] is True
    with Image.open(dem_show["gif"]) as gif:
        assert gif.n_frames == info["frames"]
    assert 10 <= info["frames"] <= 14


def test_dem_show_is_the_stored_realization(dem_show):
    scene = dem.Scene(D=1.5, mu=0.1, **SHORT)
    state = realization_seeds(1, seeding_key("dem", scene), 0, 1)[0]
    res = dem.run_realization(scene, state)
    info = json.loads(dem_show["json"].read_text())
    assert (info["n_out"], info["n_steps"], info["arch"]) == (
        res.n_out,
        res.n_steps,
        res.arch.tolist(),
    )


# elastic (gamma_n = 0), frictionless grains in a low funnel: after the shutter opens they keep
# bouncing off the walls up to the lid at y = wall_height
LID = dict(D=2.0, mu=0.0, gamma_n=0.0, n_grains=30, wall_height=16.0, t_settle=6.0, t_max=6.0,
           jam_window=2.0, t_remaining=3.0)  # fmt: skip


class LidWatch:
    """Observer: the steps (every 5) at which a live grain overlaps the lid, per phase."""

    every = 5

    def __init__(self):
        self.hits = {"settle": 0, "discharge": 0}

    def __call__(self, ev):
        s = ev.system
        alive = s.alive.astype(bool)
        if alive.any() and np.max(s.y[alive] + s.rad[alive]) > ev.scene.wall_height:
            self.hits[ev.phase] += 1


def test_frame_replay_ends_in_the_stored_state_when_grains_hit_the_lid():
    scene = dem.Scene(**LID)
    state = realization_seeds(1, point_key(t="lid"), 0, 1)[0]
    stored = dem.run_realization(scene, state, snapshot=True)  # as a sweep runs it: no observer
    assert stored.outcome != UNSTABLE  # the lid keeps every grain inside the silo
    watch = LidWatch()
    watched = dem.run_realization(scene, state, snapshot=True, observers=[watch])
    assert watch.hits["discharge"] > 10  # grains touch the lid after the opening
    assert same_realization(watched, stored)
    frames, replay = dem_frames(scene, state, stored.n_steps, 20)
    last = frames[-1]
    assert last["step"] == stored.n_steps and last["phase"] == "discharge"
    # a replay that loses the lid at the opening lets a grain fly out over the wall top
    assert np.array_equal(last["alive"], stored.snapshot["alive"])
    assert np.array_equal(last["pos"], stored.snapshot["pos"])
    assert np.array_equal(last["vel"], stored.snapshot["vel"])
    assert (replay.outcome, replay.n_out, replay.n_steps) == (
        stored.outcome, stored.n_out, stored.n_steps
    )  # fmt: skip
    assert same_realization(replay, stored)
    assert 18 <= len(frames) <= 22 and frames[0]["step"] == 0


def test_xyz_parses_back_to_the_frames_and_grains(dem_show):
    info = json.loads(dem_show["json"].read_text())
    frames = read_xyz(dem_show["xyz"])
    assert len(frames) == info["frames"]
    assert len(frames[0]["species"]) == 40  # all grains before the opening
    assert len(frames[-1]["species"]) == 40 - info["n_out"]
    times = []
    for f in frames:
        assert "Properties=species:S:1:pos:R:3:radius:R:1" in f["comment"]
        assert 'Lattice="' in f["comment"]
        times.append(float(f["comment"].split("Time=")[1].split()[0]))
        assert np.all(f["radius"] == 0.5) and np.all(f["pos"][:, 2] == 0.0)
    assert np.all(np.diff(times) > 0) and times[0] == 0.0
    assert times[-1] == pytest.approx(info["n_steps"] * dem.Scene(**SHORT).dt_eff, rel=1e-5)
    n_arch = frames[-1]["species"].count("A")
    assert n_arch == (len(info["arch"]) if info["outcome"] == "jammed" else 0)
    assert frames[0]["species"].count("A") == 0


def test_ca_show_and_its_frames(tmp_path):
    paths = show("ca", 2.5, 0.5, 1, tmp_path, r=3, frames=8)
    assert set(paths) == {"start", "end", "gif", "json"}
    assert paths["end"].read_bytes()[:8] == PNG
    info = json.loads(paths["json"].read_text())
    with Image.open(paths["gif"]) as gif:
        assert gif.n_frames == info["frames"]
    params = ca.CAParams(D=2.5, mu=0.5)
    state = realization_seeds(1, seeding_key("ca", params), 3, 4)[0]
    res = ca.run_realization(params, state, record=True, max_frames=8)
    assert (info["n_out"], info["n_steps"], info["outcome"]) == (
        res.n_out, res.n_steps, {0: "jammed", 1: "flowed", 2: "timeout"}[res.outcome]
    )  # fmt: skip
    assert info["t_jam_tau"] is None and info["flow_rate_per_tau"] is None  # no tau in the CA
    frames, walls = ca_frames(res)
    extra = 0 if np.array_equal(res.frames[-1], res.lattice) else 1  # the final state, once
    assert len(frames) == info["frames"] == len(res.frames) + extra
    assert frames[0]["alive"].sum() == params.n_grains
    assert frames[-1]["alive"].sum() == res.remaining
    assert walls.shape == (2, 4)
    if res.outcome == JAMMED:
        marked = [len(f["arch"]) > 0 for f in frames]
        assert marked[-1] and len(frames[-1]["arch"]) == res.arch_size
        first = marked.index(True)
        assert all(marked[first:])  # once formed, the arch stays highlighted
        assert all(frames[-1]["alive"][frames[-1]["arch"]])


def test_show_rejects_bad_input(tmp_path):
    with pytest.raises(ClogError, match="unknown model"):
        show("lbm", 2.0, 0.5, 1, tmp_path)
    with pytest.raises(ClogError, match="^D must"):
        show("dem", -1.0, 0.5, 1, tmp_path)
    with pytest.raises(ClogError, match="frames"):
        show("ca", 2.0, 0.5, 1, tmp_path, frames=1)
    with pytest.raises(ClogError, match="seed"):
        show("ca", 2.0, 0.5, -3, tmp_path)
