"""Intermittent flow in the recirculating silo, both models (the figures of docs/avalanches.md).

Measures, each with its 95 % interval and the CPU seconds it cost:

  1. the Beverloo exponent b of W = C (D - k)^b on D = 5..12 (no clogs at these widths: one
     steady run per D, W from its window after the first 10 %);
  2. the mean avalanche size <s>(D) at mu = 0.5 for four D or more (taps break the clogs), and
     the slope c of ln <s> = a + c D^2 (Thomas & Durian, PRL 114, 178001, 2015); for the CA
     also with the calibrated rules of docs/calibration.md (the span limit of arches);
  3. the arrest-time tail exponent alpha at two agitation strengths (no taps), where the
     goodness-of-fit test does not rule the power law out (else why not).

The DEM runs the reference contact law (docs/reference-scene.md) with recirculation
(clog.dem.flow.FlowScene); the CA its raw rules (clog.ca.flow.CAFlowParams). Each runs in a
throw-away study through clog.pipeline.avalanche, the code of ``clog avalanche``. The last line
is the CA's CPU per avalanche against the DEM's, both measured in this invocation.

    python bench/bench_avalanche.py [--model ca|dem|both] [--quick] [--workers N] [--keep DIR]

``--quick`` cuts the DEM to a few minutes (fewer D, avalanches and grains); docs/avalanches.md
records the figures of a full run and the settings that gave them. ``--keep DIR`` keeps each
measurement's study in DIR (one folder per model and measurement) instead of a throw-away one:
a second invocation with the same DIR and seed resumes them, so it simulates nothing already
stored and recomputes every statistic from the stored exits (the CPU seconds printed are those
the stored runs cost).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from clog.pipeline import flowstats as fs
from clog.pipeline.avalanche import AvalancheSpec, beverloo_of, run_avalanche
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.store import Study

SETTINGS = {
    "ca": {
        "beverloo": dict(D=tuple(range(5, 13)), params={"max_steps": 20_000}, avalanches=1),
        "sizes": dict(D=(3.0, 4.0, 5.0, 6.0), avalanches=1000),
        "alpha": dict(D=(4.0,), sigma=(0.005, 0.02), tap=(0.0,), avalanches=1000),
        "sizes_calibrated": dict(
            D=(2.0, 3.0, 4.0),
            avalanches=300,
            runs=3,
            params={
                "p_rough": 0.49,
                "mu_c": 0.198,
                "span_width": 0.707,
                "span_gain": 2.59,
                "max_steps": 5_000_000,
            },
        ),
    },
    "dem": {
        "beverloo": dict(D=tuple(range(5, 13)), params={"t_run": 60.0}, avalanches=1),
        "sizes": dict(D=(2.5, 3.0, 3.5, 4.0), avalanches=30),
        "alpha": dict(D=(3.0,), sigma=(0.5, 1.0), tap=(0.0,), avalanches=40),
    },
}
"""Per model and measurement: the AvalancheSpec fields (mu = 0.5 and tap = 1 unless given).
The CA's sizes are at whole D: a run draws its lattice registry once (ca.flow), so a fractional
D is the mix of its two orifices only over many runs."""

QUICK_DEM = {
    "beverloo": dict(D=(5.0, 7.0, 9.0, 12.0), params={"t_run": 20.0, "n_grains": 600},
                     avalanches=1),
    "sizes": dict(D=(2.5, 3.0, 3.5, 4.0), avalanches=8, params={"n_grains": 600}),
    "alpha": dict(D=(3.0,), sigma=(0.5, 1.0), tap=(0.0,), avalanches=10,
                  params={"n_grains": 600}),
}  # fmt: skip


def _spec(model: str, what: dict, seed: int) -> AvalancheSpec:
    kw = dict(what)
    kw.setdefault("mu", (0.5,))
    kw.setdefault("tap", (1.0,))
    kw["params"] = dict(kw.get("params", {}))
    return AvalancheSpec(model=model, seed=seed, **kw)


def _run(
    model: str, settings: dict, name: str, workers: int | None, seed: int, keep: Path | None
) -> tuple[pd.DataFrame, float]:
    """The summary of the measurement ``settings[name]`` and the CPU seconds of its runs; its
    study is ``keep/<model>_<name>`` when ``keep`` is given (resumed if there), else a
    throw-away one."""
    spec = _spec(model, settings[name], seed)
    with tempfile.TemporaryDirectory() as tmp, LocalExecutor(workers) as ex:
        out = Path(tmp) / "s" if keep is None else Path(keep) / f"{model}_{name}"
        summary = run_avalanche(out, spec, ex).summary
        with Study.open(out) as st:
            cpu = float(st.realizations(spec.flow_model)["cpu_s"].sum())
    return summary, cpu


def _iv(v, lo, hi, f="{:.3g}") -> str:
    return f"{f.format(v)} [{f.format(lo)}, {f.format(hi)}]"


def bench_model(model: str, settings: dict, workers, seed: int, keep: Path | None = None) -> float:
    """Print one model's three measurements; return its CPU seconds per avalanche."""
    unit = "CA step" if model == "ca" else "tau"
    print(f"== {model.upper()} ==")
    sm, cpu_b = _run(model, settings, "beverloo", workers, seed, keep)
    fit = beverloo_of(sm)  # weighted by W's one-sigma (batch-means) errors
    for r in sm.itertuples():
        print(f"  W(D={r.D:g}) = {_iv(r.flow_rate, r.flow_rate_low, r.flow_rate_high)}"
              f" grains/{unit}")  # fmt: skip
    f, g = fit.free, fit.b32
    print(f"  Beverloo, b free: b = {_iv(f.b.value, f.b.low, f.b.high)}, k ="
          f" {_iv(f.k.value, f.k.low, f.k.high)} d, C = {f.C.value:.3g}; chi2/dof ="
          f" {f.chi2_red:.3g}  ({cpu_b:.1f} CPU s)")  # fmt: skip
    print(f"  Beverloo, b = 3/2: k = {_iv(g.k.value, g.k.low, g.k.high)} d, C ="
          f" {_iv(g.C.value, g.C.low, g.C.high)}; chi2/dof = {g.chi2_red:.3g}")  # fmt: skip
    sm, cpu_s = _run(model, settings, "sizes", workers, seed, keep)
    n_av = int(sm["n_avalanches"].sum() + sm["n_first_discarded"].sum())
    for r in sm.itertuples():
        print(f"  <s>(D={r.D:g}) = {_iv(r.mean_size, r.mean_size_low, r.mean_size_high)} grains"
              f" ({r.n_avalanches} avalanches); exponential tail scale s_c ="
              f" {_iv(r.size_scale, r.size_scale_low, r.size_scale_high)}")  # fmt: skip
    ok = sm.dropna(subset=["mean_size"])
    if len(ok) >= 3:
        gr = fs.mean_size_vs_D2(ok["D"], ok["mean_size"], ok["mean_size_low"],
                                ok["mean_size_high"])  # fmt: skip
        lin = np.polyfit(ok["D"], np.log(ok["mean_size"]), 1)
        steps = np.round(np.diff(np.log(ok["mean_size"].to_numpy())), 2).tolist()
        print(f"  ln <s> = a + c D^2: c = {_iv(gr.c.value, gr.c.low, gr.c.high)} per d^2,"
              f" chi2/dof = {gr.chi2_red:.3g}; against D: slope {lin[0]:.3g} per d;"
              f" ln <s> steps from one D to the next: {steps}  ({cpu_s:.1f} CPU s)")  # fmt: skip
    if "sizes_calibrated" in settings:
        sm, cpu_c = _run(model, settings, "sizes_calibrated", workers, seed, keep)
        for r in sm.itertuples():
            print(f"  calibrated CA (docs/calibration.md's fit): <s>(D={r.D:g}) ="
                  f" {_iv(r.mean_size, r.mean_size_low, r.mean_size_high)} grains")  # fmt: skip
        lg = np.log(sm["mean_size"].to_numpy())
        print(f"  calibrated CA: ln <s> steps per d: {np.round(np.diff(lg), 2).tolist()}"
              f"  ({cpu_c:.1f} CPU s)")  # fmt: skip
    sm, cpu_a = _run(model, settings, "alpha", workers, seed, keep)
    n_av += int(sm["n_avalanches"].sum() + sm["n_first_discarded"].sum())
    for r in sm.itertuples():
        head = f"  alpha(D={r.D:g}, sigma={r.sigma:g})"
        if np.isfinite(r.alpha):
            verdict = {True: "clogged", False: "intermittent"}.get(r.clogged, "undecided")
            print(f"{head} = {_iv(r.alpha, r.alpha_low, r.alpha_high)} (t_min {r.t_min:.3g}"
                  f" {unit}, {r.n_tail} in the tail, goodness-of-fit p = {r.alpha_gof_p:.2f}):"
                  f" {verdict}  <s> = {r.mean_size:.3g}")  # fmt: skip
        else:
            print(f"{head}: none ({r.alpha_note})  <s> = {r.mean_size:.3g}"
                  f" ({r.n_avalanches} avalanches)")  # fmt: skip
    print(f"  ({cpu_a:.1f} CPU s)")
    per = (cpu_s + cpu_a) / max(n_av, 1)
    print(f"  CPU per avalanche (sizes and alpha runs): {per:.3g} s")
    return per


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=["ca", "dem", "both"], default="both")
    ap.add_argument("--quick", action="store_true", help="a few-minute DEM run")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="keep (and resume) the studies here")
    a = ap.parse_args()
    t0 = time.perf_counter()
    per = {}
    for model in ["ca", "dem"] if a.model == "both" else [a.model]:
        st = SETTINGS[model] if not (model == "dem" and a.quick) else QUICK_DEM
        per[model] = bench_model(model, st, a.workers, a.seed, a.keep)
    if len(per) == 2:
        print(f"CPU per avalanche: DEM {per['dem']:.3g} s, CA {per['ca']:.3g} s:"
              f" the CA is {per['dem'] / per['ca']:.3g}x cheaper")  # fmt: skip
    print(f"wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
