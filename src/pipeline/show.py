"""``clog show``: one realization of either model, as pictures, an animation and a trajectory.

The realization is the one a sweep with ``--seed seed`` stores as index ``r`` at (D, mu) with
the same scene: its seed state is ``realization_seeds(seed, seeding_key(model, params), r, r+1)``.
Written into ``out_dir`` under the stem ``<model>_D<D>_mu<mu>_seed<seed>_r<r>``:

* ``<stem>_start.png``, ``<stem>_open.png`` (DEM: the settled packing as the shutter opens),
  ``<stem>_end.png``: the end picture draws the arch in red (and, for the DEM, the normal contact
  forces);
* ``<stem>.gif``: the animation of the discharge (matplotlib's PillowWriter), the arch in red from
  the frame where it has formed on;
* ``<stem>.xyz`` (DEM): the trajectory as extended XYZ, one block per frame: a count line, a
  comment line ``Lattice="..." Origin="..." Properties=species:S:1:pos:R:3:radius:R:1 Time=t``
  and one row per grain inside the silo (species ``G``, ``A`` for arch grains once formed), which
  OVITO and ParaView read;
* ``<stem>.json``: the outcome record and, for the DEM, whether the frame replay reproduced the
  realization bit for bit.

The DEM frames come from the protocol itself: :func:`dem.run_realization` with a
:class:`dem.protocol.FrameRecorder` observer (observers never change the run), replayed after the
stored run (no observer) so that its frame interval spreads ``frames`` over the run's steps;
the replay's end state (positions, velocities, outcome, n_out, n_steps) is compared with the
stored run's bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from clog.pipeline import figures
from clog.pipeline.errors import ClogError
from clog.pipeline.store import write_atomic

DEFAULT_FRAMES = 120
ARCH_RGBA = (0.85, 0.1, 0.1, 1.0)
GRAIN_RGBA = (0.7, 0.75, 0.85, 1.0)


def _stem(model: str, D: float, mu: float, seed: int, r: int) -> str:
    return f"{model}_D{D:g}_mu{mu:g}_seed{seed}_r{r}"


@dataclasses.dataclass(frozen=True)
class ShowResult:
    """What ``clog show`` made: the realization (model, D, mu, seed, index), its outcome by name
    ("jammed", "flowed", "timeout", "unstable"), the grains that left (``n_out``) and the files
    written (:func:`show`'s keys)."""

    model: str
    D: float
    mu: float
    seed: int
    realization: int
    outcome: str
    n_out: int
    paths: dict[str, Path]


def show(
    model: str, D: float, mu: float, seed: int, out_dir, r: int = 0, frames: int = DEFAULT_FRAMES,
    **scene_overrides,
) -> dict[str, Path]:  # fmt: skip
    """Run realization ``r`` of ``model`` at (D, mu) under root seed ``seed``; write its pictures.

    ``scene_overrides`` are further fields of the model's parameters (``dem.Scene`` or
    ``ca.CAParams``); ``frames`` bounds the number of animation frames. Returns the written
    paths keyed ``start``, ``end``, ``gif``, ``json`` and, for the DEM, ``open`` and ``xyz``.
    """
    return show_realization(model, D, mu, seed, out_dir, r, frames, **scene_overrides).paths


def show_realization(
    model: str, D: float, mu: float, seed: int, out_dir, r: int = 0, frames: int = DEFAULT_FRAMES,
    **scene_overrides,
) -> ShowResult:  # fmt: skip
    """:func:`show`, returning the realization's :class:`ShowResult`."""
    from clog.pipeline.models import get_model
    from clog.pipeline.sweep import seeding_key
    from clog.rng import realization_seeds

    spec = get_model(model)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ClogError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(r, int) or isinstance(r, bool) or r < 0:
        raise ClogError(f"r must be a non-negative integer, got {r!r}")
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < 2:
        raise ClogError(f"frames must be an integer >= 2, got {frames!r}")
    try:
        params = spec.params(D=float(D), mu=float(mu), **scene_overrides)
    except (TypeError, ValueError) as exc:
        raise ClogError(str(exc).splitlines()[0]) from None
    state = realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClogError(f"cannot create folder {str(out)!r}: {exc.strerror}") from None
    stem = out / _stem(model, float(D), float(mu), seed, r)
    make = _show_dem if model == "dem" else _show_ca
    paths, summary = make(params, state, stem, frames)
    return ShowResult(model, float(D), float(mu), seed, r, summary["outcome"],
                      int(summary["n_out"]), paths)  # fmt: skip


# -- DEM ------------------------------------------------------------------------------------------
def dem_frames(scene, state, n_steps: int, frames: int) -> tuple[list[dict], object]:
    """Replay the protocol from ``state`` with a frame recorder, one frame every
    ceil(n_steps / (frames - 1)) steps (plus placement, end of settling and the end): about
    ``frames`` frames for a realization of ``n_steps`` steps. Each frame: step, time (tau),
    phase, pos, vel, radius, alive. Returns (frames, the replay's DEMResult with its snapshot).
    """
    from clog.dem.protocol import FrameRecorder, run_realization

    rec = FrameRecorder(max(1, math.ceil(n_steps / (frames - 1))))
    res = run_realization(scene, state, snapshot=True, observers=[rec])
    return rec.frames, res


def same_realization(a, b) -> bool:
    """Whether two DEMResults with snapshots are the same run: outcome, n_out, n_steps, arch and
    the end state (alive, positions, velocities) bit for bit."""
    if (a.outcome, a.n_out, a.n_steps) != (b.outcome, b.n_out, b.n_steps):
        return False
    if not np.array_equal(a.arch, b.arch):
        return False
    return all(np.array_equal(a.snapshot[k], b.snapshot[k]) for k in ("alive", "pos", "vel"))


def _show_dem(scene, state, stem: Path, frames: int) -> tuple[dict[str, Path], dict]:
    from clog import dem
    from clog.dem.protocol import steps_of
    from clog.dem.run import BATCH_KEYS
    from clog.outcomes import JAMMED, NAMES

    stored = dem.run_realization(scene, state, snapshot=True)
    fr, res = dem_frames(scene, state, int(stored.n_steps), frames)
    same = same_realization(res, stored)
    end = res.snapshot
    arch = np.asarray(res.arch, int) if res.outcome == JAMMED else np.zeros(0, int)
    # the arch is marked from the last exit on
    formed = steps_of(scene.t_settle, scene.dt_eff) + res.t_jam_steps if arch.size else math.inf
    for f in fr:
        f["arch"] = arch if f["step"] >= formed else np.zeros(0, int)
    walls = np.asarray(end["walls"], float)
    shutter = np.vstack([walls, [[-scene.D / 2, 0.0, scene.D / 2, 0.0]]])
    paths = {}
    title = f"DEM D={scene.D:g} mu={scene.mu:g}"
    ax = figures.grains({**fr[0], "walls": shutter}, forces=False, title=f"{title}: start (t = 0)")
    paths["start"] = _save(ax, stem.with_name(stem.name + "_start.png"))
    opened = [f for f in fr if f["phase"] == "settle"][-1]
    ax = figures.grains(
        {**opened, "walls": shutter}, forces=False,
        title=f"{title}: settled, shutter opens (t = {opened['time']:.3g})",
    )  # fmt: skip
    paths["open"] = _save(ax, stem.with_name(stem.name + "_open.png"))
    ax = figures.grains(
        dem_snap(end), arch,
        title=f"{title}: end, {NAMES[res.outcome]} (t = {res.n_steps * scene.dt_eff:.3g})",
    )  # fmt: skip
    paths["end"] = _save(ax, stem.with_name(stem.name + "_end.png"))
    paths["gif"] = animate(
        fr, stem.with_name(stem.name + ".gif"), walls_of=lambda f: shutter
        if f["phase"] == "settle" else walls, title=title,
    )  # fmt: skip
    paths["xyz"] = write_xyz(stem.with_name(stem.name + ".xyz"), fr, walls)
    summary = {
        "model": "dem",
        "scene": _jsonable(scene),
        "outcome": NAMES[stored.outcome],
        "reason": stored.reason,
        **{k: _number(getattr(stored, k)) for k in BATCH_KEYS if k != "outcome"},
        "arch": arch.tolist(),
        "frames": len(fr),
        "replay_matches_realization": same,
    }
    paths["json"] = _write_json(stem.with_name(stem.name + ".json"), summary)
    return paths, summary


def _number(v):
    """A JSON number: ints as int, NaN and infinities as None."""
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def dem_snap(snap: dict) -> dict:
    """A DEM snapshot dict (dem.run.snapshot) in the form :func:`pipeline.figures.grains` draws."""
    return {
        "pos": snap["pos"],
        "radius": snap["radius"],
        "alive": snap["alive"],
        "pairs": snap["contacts"],
        "fn": snap["fn"],
        "walls": snap["walls"],
    }


def write_xyz(path: Path, frames: list[dict], walls) -> Path:
    """Extended XYZ of ``frames`` (grains inside the silo only), written atomically."""
    walls = np.asarray(walls, float).reshape(-1, 4)
    xs = np.concatenate([walls[:, 0], walls[:, 2]])
    ys = np.concatenate([walls[:, 1], walls[:, 3]])
    x0, x1 = float(xs.min()) - 1.0, float(xs.max()) + 1.0
    y0, y1 = -3.0, float(ys.max()) + 1.0
    head = (
        f'Lattice="{x1 - x0:.6g} 0 0 0 {y1 - y0:.6g} 0 0 0 1" Origin="{x0:.6g} {y0:.6g} -0.5"'
        ' pbc="F F F" Properties=species:S:1:pos:R:3:radius:R:1'
    )

    def write(tmp):
        with open(tmp, "w", encoding="ascii") as fh:
            for f in frames:
                alive = np.asarray(f["alive"], bool)
                idx = np.flatnonzero(alive)
                arch = np.zeros(alive.size, bool)
                if len(f.get("arch", ())):
                    arch[np.asarray(f["arch"], int)] = True
                fh.write(f"{idx.size}\n{head} Time={f['time']:.6g} phase={f['phase']}\n")
                for i in idx:
                    x, y = f["pos"][i]
                    fh.write(
                        f"{'A' if arch[i] else 'G'} {x:.6f} {y:.6f} 0.0 {f['radius'][i]:.6f}\n"
                    )

    return write_atomic(path, write)


def read_xyz(path) -> list[dict]:
    """Frames of an extended XYZ file: each ``{"comment", "species", "pos" (n, 3), "radius"}``."""
    lines = Path(path).read_text(encoding="ascii").splitlines()
    out = []
    i = 0
    while i < len(lines):
        n = int(lines[i])
        comment = lines[i + 1]
        rows = [ln.split() for ln in lines[i + 2 : i + 2 + n]]
        if len(rows) != n or any(len(r) != 5 for r in rows):
            raise ValueError(f"{path}: frame {len(out)} is truncated or malformed")
        out.append(
            {
                "comment": comment,
                "species": [r[0] for r in rows],
                "pos": np.array([[float(v) for v in r[1:4]] for r in rows]).reshape(-1, 3),
                "radius": np.array([float(r[4]) for r in rows]),
            }
        )
        i += 2 + n
    return out


# -- the animation ---------------------------------------------------------------------------------
def animate(frames: list[dict], path: Path, walls_of, title: str = "", fps: int = 12) -> Path:
    """A GIF of disc frames (pos, radius, alive, time, arch) drawn as discs, written atomically."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.collections import EllipseCollection, LineCollection

    fig, ax = figures.plt.subplots(figsize=(4.2, 5.2), constrained_layout=True)
    allpos = np.concatenate([f["pos"][f["alive"]] for f in frames if f["alive"].any()])
    lo, hi = allpos.min(axis=0) - 1.5, allpos.max(axis=0) + 1.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(min(lo[1], -2.5), hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    d = 2 * np.asarray(frames[0]["radius"], float)
    discs = EllipseCollection(
        d, d, np.zeros_like(d), units="xy", offsets=frames[0]["pos"],
        offset_transform=ax.transData, edgecolors="0.3", linewidths=0.3,
    )  # fmt: skip
    ax.add_collection(discs)
    wall_lines = LineCollection([], colors="k", linewidths=2)
    ax.add_collection(wall_lines)
    label = ax.set_title(title)

    def draw(k):
        f = frames[k]
        rgba = np.tile(GRAIN_RGBA, (len(f["alive"]), 1))
        if len(f.get("arch", ())):
            rgba[np.asarray(f["arch"], int)] = ARCH_RGBA
        rgba[~f["alive"], 3] = 0.0
        edge = np.tile((0.3, 0.3, 0.3, 1.0), (len(f["alive"]), 1))
        edge[~f["alive"], 3] = 0.0
        discs.set_offsets(f["pos"])
        discs.set_facecolor(rgba)
        discs.set_edgecolor(edge)
        wall_lines.set_segments(np.asarray(walls_of(f), float).reshape(-1, 2, 2))
        label.set_text(f"{title}  t = {f['time']:.3g} ({f['phase']})")
        return discs, wall_lines, label

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    try:
        write_atomic(path, lambda tmp: anim.save(tmp, writer=PillowWriter(fps=fps), dpi=80))
    finally:
        figures.plt.close(fig)
    return path


def _save(ax, path: Path) -> Path:
    figures.save(ax, path)
    return path


def _jsonable(params) -> dict:
    return dataclasses.asdict(params)


def _write_json(path: Path, obj) -> Path:
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=1) + "\n"))


# -- CA -------------------------------------------------------------------------------------------
def ca_frames(res) -> tuple[list[dict], np.ndarray]:
    """Disc frames of a recorded CA realization: every funnel or exit site is a slot (centre
    from :meth:`ca.lattice.Geometry.xy`, radius 0.5 d), ``alive`` where it holds a grain.

    The arch sites are marked from the first frame from which they stay occupied and no grain
    leaves any more (the arch has formed). Returns (frames, wall segments (2, 4))."""
    from clog.ca.lattice import GRAIN, VOID, WALL

    g = res.geometry
    lat = np.asarray(res.lattice)
    stack = np.asarray(res.frames)
    steps = np.asarray(res.frame_steps)
    if not len(stack) or not np.array_equal(stack[-1], lat):  # the final state, once
        stack = np.concatenate([stack, lat[None]])
        last = max(res.n_steps, int(steps[-1]) + 1 if len(steps) else 0)
        steps = np.concatenate([steps, [last]])
    site = np.any((stack != WALL) & (stack != VOID), axis=0)
    rows, cols = np.nonzero(site)
    x, y = g.xy(rows, cols)
    pos = np.stack([x, y], axis=1)
    occ = stack[:, rows, cols] == GRAIN
    arch = np.zeros(0, int)
    formed = len(stack)
    if res.arch is not None and len(res.arch):
        slot = {(int(r), int(k)): i for i, (r, k) in enumerate(zip(rows, cols, strict=True))}
        arch = np.array([slot[(int(r), int(k))] for r, k in res.arch])
        ok = occ[:, arch].all(axis=1) & (occ.sum(axis=1) == occ[-1].sum())
        formed = len(stack) - int(np.argmin(ok[::-1])) if not ok.all() else 0
    frames = [
        {
            "step": int(steps[f]),
            "time": float(steps[f]),
            "phase": "discharge",
            "pos": pos,
            "radius": np.full(len(pos), 0.5),
            "alive": occ[f],
            "arch": arch if f >= formed else np.zeros(0, int),
        }
        for f in range(len(stack))
    ]
    (xl, yl), (xr, yr) = g.wall_lines()
    walls = np.array([[xl[0], yl[0], xl[1], yl[1]], [xr[0], yr[0], xr[1], yr[1]]], float)
    return frames, walls


def _show_ca(params, state, stem: Path, frames: int) -> tuple[dict[str, Path], dict]:
    from clog import ca
    from clog.outcomes import NAMES, RESULT_COLUMNS

    res = ca.run_realization(params, state, record=True, max_frames=max(2, frames))
    fr, walls = ca_frames(res)
    title = f"CA D={params.D:g} mu={params.mu:g}"
    paths = {}
    ax = figures.grains(
        {**fr[0], "walls": walls}, forces=False, title=f"{title}: settled, at opening"
    )
    paths["start"] = _save(ax, stem.with_name(stem.name + "_start.png"))
    ax = figures.grains(
        {**fr[-1], "walls": walls}, fr[-1]["arch"], forces=False,
        title=f"{title}: end, {NAMES[res.outcome]} (step {res.n_steps})",
    )  # fmt: skip
    paths["end"] = _save(ax, stem.with_name(stem.name + "_end.png"))
    paths["gif"] = animate(
        fr, stem.with_name(stem.name + ".gif"), walls_of=lambda f: walls, title=title
    )
    arch = [] if res.arch is None else np.asarray(res.arch).tolist()
    summary = {
        "model": "ca",
        "params": _jsonable(params),
        "outcome": NAMES[res.outcome],
        **{k: _number(getattr(res, k, math.nan)) for k in RESULT_COLUMNS if k != "outcome"},
        "arch_sites": arch,
        "frames": len(fr),
    }
    paths["json"] = _write_json(stem.with_name(stem.name + ".json"), summary)
    return paths, summary
