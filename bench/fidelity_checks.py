"""Deterministic two-code checks behind docs/dem.md's LAMMPS comparison (no statistics).

Each check runs the same few-grain set-up in LAMMPS (lmp, GRANULAR: gran/hooke/history,
wall/gran, fix nve/sphere disc) and in our DEM (clog.dem.integrate), reference-scene contact
parameters (k_n = 2e5, gamma_n = 50, k_t = 2/7 k_n, gamma_t = gamma_n / 2, dt = 1e-4), and
prints both and their difference:

1. head-on grain-grain collision at relative speed 2: restitution e and contact time t_c
   (analytic: e = 0.883, t_c = 4.97e-3 tau), which the dampers' velocity (ours: predicted full
   step; LAMMPS: half step) changes;
2. normal disc-wall collision at speed 1 (analytic e = 0.839 with m_eff = m);
3. oblique disc-wall impact at (1, -1), mu = 0.5: outgoing velocity and spin (tangential
   damping, Coulomb cap, disc inertia I = m R^2 / 2);
0. the grain mass LAMMPS gives a d = 1 disc of density 4/pi: ``set density`` (the sphere volume,
   m = 2/3, as bench/lammps/reference.in once had) and ``set density/disc`` (m = 1), and the
   head-on restitution of the first;
4. a disc rolling down the left funnel wall (60 degrees, mu = 0.5, gravity) past its end at the
   orifice: its position and velocity 0.6 tau later, for LAMMPS's prism walls (a solid
   parallelogram, contacts with its corner) and its region walls (no contact at the wall end),
   against our finite segment (end point included);
5. the initial placement of bench/lammps/fidelity.in against dem.protocol.build_system: lattice
   sites, jitter bounds, velocity spread.

    python bench/fidelity_checks.py
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from clog.dem import integrate as ig
from clog.dem.walls import funnel_walls

K_N, G_N, DT = 2e5, 50.0, 1e-4

HEAD = """dimension 2
units lj
atom_style sphere
atom_modify map array
boundary f f p
comm_modify vel yes
region box block -20 20 -20 20 -0.5 0.5
create_box 1 box
neighbor 0.2 bin
neigh_modify delay 0 every 1 check yes
pair_style gran/hooke/history 2e5 NULL 50.0 NULL {mu} 1
pair_coeff * *
timestep 1e-4
"""

ATOMS = """set group all density/disc 1.2732395
set group all diameter 1.0
fix 1 all nve/sphere disc
fix 2 all enforce2d
compute om all property/atom omegaz
variable w1 equal c_om[1]
thermo_style custom step v_w1
thermo_modify format float %.12g
thermo 100000
"""

OUT = 'print "OUT $(x[1]:%.10f) $(y[1]:%.10f) $(vx[1]:%.10f) $(vy[1]:%.10f) $(v_w1:%.10f)"\n'

WALLS_PRISM = """region lsolid prism {a} {b} 0 40 -0.5 0.5 {c} 0 0 units box side out
fix wl all wall/gran/region hooke/history 2e5 NULL 50.0 NULL {mu} 1 region lsolid
"""

WALLS_REGION = """region lw plane {hw} 0 0 {st} {ct} 0 side in
region up block -20 20 0 19 -0.5 0.5 units box
region down block -20 20 -20 0 -0.5 0.5 units box
region funnel intersect 2 lw up
region inside union 2 funnel down
fix w all wall/gran/region hooke/history 2e5 NULL 50.0 NULL {mu} 1 region inside
"""


def lammps_log(script: str) -> str:
    """Run a LAMMPS script in a scratch folder; its log (RuntimeError with the log's tail)."""
    lmp = shutil.which("lmp")
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "in.txt").write_text(script)
        r = subprocess.run(
            [lmp, "-in", "in.txt", "-log", "log.txt", "-screen", "none"],
            cwd=tmp,
            env=dict(os.environ, OMP_NUM_THREADS="1"),
            capture_output=True,
        )
        log = Path(tmp, "log.txt").read_text()
    if r.returncode:
        raise RuntimeError("LAMMPS failed:\n" + log[-600:])
    return log


def lammps(script: str) -> list[list[float]]:
    """Run a LAMMPS script; the numbers of each 'OUT ...' line it prints."""
    log = lammps_log(script)
    return [[float(v) for v in m.split()] for m in re.findall(r"^OUT (.*)$", log, re.M)]


def params(mu: float, g: float = 0.0) -> ig.Params:
    return ig.Params(k_n=K_N, gamma_n=G_N, k_t=2 / 7 * K_N, gamma_t=G_N / 2, mu=mu, g=g, dt=DT)


def ours(x, y, vx, vy, walls, mu, g, steps, probe=None):
    """Run our integrator; returns the final (x, y, vx, vy, w) of grain 0 and probe's values."""
    n = len(x)
    s = ig.make_system(np.array(x, float), np.array(y, float), np.array(vx, float),
                       np.array(vy, float), np.full(n, 0.5), np.ones(n),
                       np.asarray(walls, float).reshape(-1, 4), params(mu, g))  # fmt: skip
    ig.init(s)
    seen = []
    for _ in range(steps):
        ig.step(s, 1)
        if probe is not None:
            seen.append(probe(s))
    return (s.x[0], s.y[0], s.vx[0], s.vy[0], s.w[0]), seen


def grain_mass() -> None:
    out = {}
    for kw in ("density", "density/disc"):
        sc = HEAD.format(mu=0.0) + "create_atoms 1 single -0.6 0 0 units box\n"
        sc += "create_atoms 1 single 0.6 0 0 units box\n"
        sc += ATOMS.replace("density/disc", kw) + "velocity all set 0 0 0\n"
        sc += "set atom 1 vx 1.0\nset atom 2 vx -1.0\nvariable m equal mass[1]\n"
        sc += 'run 1500\nprint "OUT $(v_m:%.8f) $(vx[2]:%.8f)"\n'
        out[kw] = lammps(sc)[0]
    print("0. LAMMPS grain mass of a d = 1 disc, density 4/pi (head-on e at relative speed 2)")
    for kw, (m, e) in out.items():
        print(f"   set {kw:12s}: m = {m:.5f}  e = {e:.5f}")


def placement() -> None:
    from clog.dem.protocol import build_system, lattice_sites
    from clog.dem.scene import Scene
    from clog.rng import seeds

    here = Path(__file__).resolve().parent / "lammps" / "fidelity.in"
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [shutil.which("lmp"), "-in", str(here), "-log", "none", "-screen", "none",
               "-var", "D", "3.25", "-var", "seed", "4242", "-var", "settle", "0",
               "-var", "nwin", "1", "-var", "win", "0.0001"]  # fmt: skip
        subprocess.run(cmd, cwd=tmp, check=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
        lines = Path(tmp, "placed.txt").read_text().splitlines()
    a = np.array([ln.split() for ln in lines[9:]], dtype=float)
    xs, ys = lattice_sites(Scene(D=3.25))
    sites = np.stack([xs, ys], axis=1)
    d = np.abs(a[:, None, 1:3] - sites[None, :, :]).max(axis=2)
    nearest = d.argmin(axis=1)
    sc = Scene(D=3.25)
    s = build_system(sc, seeds("dem", sc, 1, 0)[0])
    ours = np.abs(np.stack([s.x, s.y], axis=1) - sites).max()
    print("5. placement (D = 3.25): LAMMPS create_atoms + displace_atoms random 0.04 + velocity"
          " create 0.01 against build_system")  # fmt: skip
    print(f"   LAMMPS: {a.shape[0]} grains on {np.unique(nearest).size} distinct sites of ours, "
          f"max |x - site| = {d.min(axis=1).max():.4f} d (ours {ours:.4f}); velocity s.d. "
          f"({a[:, 3].std():.4f}, {a[:, 4].std():.4f}) (ours ({s.vx.std():.4f}, "
          f"{s.vy.std():.4f})); net momentum LAMMPS ({a[:, 3].sum():+.1e}, {a[:, 4].sum():+.1e})"
          f" ours ({s.vx.sum():+.2f}, {s.vy.sum():+.2f})")  # fmt: skip


def head_on() -> None:
    steps = 1500
    sc = HEAD.format(mu=0.0) + "create_atoms 1 single -0.6 0 0 units box\n"
    sc += "create_atoms 1 single 0.6 0 0 units box\n" + ATOMS
    sc += "velocity all set 0 0 0\nset atom 1 vx 1.0\nset atom 2 vx -1.0\n"
    sc += "variable gap equal x[2]-x[1]-1.0\nthermo_style custom step v_gap v_w1\nthermo 1\n"
    sc += f"run {steps}\n" + OUT.replace("[1]", "[2]").replace("v_w1", "v_gap")
    log = lammps_log(sc)
    rows = re.findall(r"^\s*(\d+)\s+(-?[0-9.eE+-]+)\s+(-?[0-9.eE+-]+)\s*$", log, re.M)
    gap_l = np.array([float(r[1]) for r in rows])
    vx2 = float(re.search(r"^OUT (.*)$", log, re.M).group(1).split()[2])
    e_l, tc_l = vx2, _contact_time(gap_l[1:])
    (_, _, _, _, _), gaps = ours([-0.6, 0.6], [0, 0], [1, -1], [0, 0], np.zeros((0, 4)), 0.0, 0.0,
                                 steps, lambda s: (s.x[1] - s.x[0] - 1.0, s.vx[1]))  # fmt: skip
    gap_o = np.array([g for g, _ in gaps])
    e_o, tc_o = gaps[-1][1], _contact_time(gap_o)
    w0 = math.sqrt(K_N / 0.5)
    tc = math.pi / math.sqrt(w0 * w0 - G_N * G_N / 4)
    e = math.exp(-G_N * tc / 2)
    print("1. head-on grain-grain collision (relative speed 2)")
    print(f"   e:   analytic {e:.5f}  ours {e_o:.5f} ({e_o / e - 1:+.2%})  LAMMPS {e_l:.5f} "
          f"({e_l / e - 1:+.2%})")  # fmt: skip
    print(f"   t_c: analytic {tc:.5f}  ours {tc_o:.5f} ({tc_o / tc - 1:+.2%})  LAMMPS {tc_l:.5f} "
          f"({tc_l / tc - 1:+.2%})")  # fmt: skip


def _contact_time(gap) -> float:
    """Time (tau) with gap < 0, the zero crossings interpolated (gap sampled every step)."""
    gap = np.asarray(gap)
    k = np.flatnonzero(gap < 0)
    a, b = k[0], k[-1] + 1
    t_in = (a - 1) + gap[a - 1] / (gap[a - 1] - gap[a])
    t_out = (b - 1) + gap[b - 1] / (gap[b - 1] - gap[b])
    return (t_out - t_in) * DT


def wall_impacts() -> None:
    steps = 1000
    floor = [[-10.0, 0.0, 10.0, 0.0]]
    for name, vx, mu in (
        ("2. normal disc-wall collision, v = (0, -1)", 0.0, 0.0),
        ("3. oblique disc-wall impact, v = (1, -1), mu = 0.5", 1.0, 0.5),
    ):
        sc = HEAD.format(mu=mu) + "create_atoms 1 single 0 0.55 0 units box\n" + ATOMS
        sc += f"velocity all set {vx} -1 0\n"
        sc += f"fix fl all wall/gran hooke/history 2e5 NULL 50.0 NULL {mu} 1 yplane 0.0 NULL\n"
        sc += f"run {steps}\n" + OUT
        ((lx, ly, lvx, lvy, lw),) = lammps(sc)
        (ox, oy, ovx, ovy, ow), _ = ours([0.0], [0.55], [vx], [-1.0], floor, mu, 0.0, steps)
        print(name)
        print(f"   out (vx, vy, w): ours ({ovx:.5f}, {ovy:.5f}, {ow:.5f})  LAMMPS ({lvx:.5f}, "
              f"{lvy:.5f}, {lw:.5f});  difference ({ovx - lvx:+.1e}, {ovy - lvy:+.1e}, "
              f"{ow - lw:+.1e})")  # fmt: skip


def wall_end() -> None:
    D, mu = 3.0, 0.5
    hw = D / 2
    st, ct = math.sin(math.radians(60)), math.cos(math.radians(60))
    # a disc touching the left wall 0.3 d above its end, at rest; released under gravity
    s0 = 0.3
    px = -hw - s0 * ct + 0.5 * st
    py = s0 * st + 0.5 * ct
    steps = 14000
    rows = {}
    run = 40 * ct / st
    walls = {"prism": WALLS_PRISM.format(a=-hw - 3, b=-hw, c=-run, mu=mu),
             "region": WALLS_REGION.format(hw=-hw, st=st, ct=ct, mu=mu)}  # fmt: skip
    for name, w in walls.items():
        sc = HEAD.format(mu=mu) + w + f"create_atoms 1 single {px} {py} 0 units box\n" + ATOMS
        sc += "velocity all set 0 0 0\nfix g all gravity 1.0 vector 0 -1 0\n"
        sc += f"run {steps}\n" + OUT
        rows[name] = lammps(sc)[0]
    ow = funnel_walls(D, 60.0, 40.0, False)[:1]
    (x, y, vx, vy, w), _ = ours([px], [py], [0.0], [0.0], ow, mu, 1.0, steps)
    print(
        f"4. disc rolling off the left wall's end (D = {D:g}, mu = {mu:g}), "
        f"{steps * DT:g} tau after release (x, y, vx, vy, w)"
    )
    print(f"   ours (segment end point): ({x:.4f}, {y:.4f}, {vx:.4f}, {vy:.4f}, {w:.4f})")
    for name, r in rows.items():
        print(f"   LAMMPS {name:6s}:              ({r[0]:.4f}, {r[1]:.4f}, {r[2]:.4f}, {r[3]:.4f},"
              f" {r[4]:.4f});  |dx| = {math.hypot(r[0] - x, r[1] - y):.4f} d")  # fmt: skip


if __name__ == "__main__":
    if shutil.which("lmp") is None:
        raise SystemExit("lmp is not installed")
    grain_mass()
    head_on()
    wall_impacts()
    wall_end()
    placement()
