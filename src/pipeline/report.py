"""``clog report``: the CA screen and the DEM refinement of a study, side by side, in one HTML file.

The report folder (default ``<study>/report``) holds ``report.html`` (self-contained: figures
embedded as base64 PNG), the PNG files and the CSV tables it was built from. Every number carries
its 95 % interval (Wilson for P_jam, 1.96 s.e.m. for means, 1 s.e. for fitted D50) and the CPU
seconds spent on the realizations behind it.

Comparing the models uses the study's CA -> DEM mapping (meta key ``refine``):
``D_dem = a D_ca + b``, ``mu_dem = c mu_ca + e``; without one the identity is used and said so.

* P_jam per DEM point: the CA's P_jam at the mapped point ``((D - b)/a, (mu - e)/c)``, bilinear in
  the CA grid (its Wilson ends likewise), and the difference DEM - CA with Newcombe's hybrid score
  interval (Newcombe, Stat. Med. 17, 873, 1998, method 10).
* D50 per DEM friction: the CA's logistic D50 at the mapped friction (linear in mu between the
  CA's fitted rows) and the DEM's; the calibration is the weighted least-squares line
  ``D50_dem = slope D50_ca + intercept`` with effective variance
  ``s_dem^2 + slope^2 s_ca^2`` (iterated), standard errors from the covariance with absolute
  sigma, and chi^2 / dof; a faithful mapping gives slope = a, intercept = b.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from clog.outcomes import JAMMED, UNSTABLE
from pipeline import figures
from pipeline.errors import ClogError
from pipeline.stats import (
    Z95,
    fit_transition,
    interpolated_transition,
    logistic,
    point_table,
    wilson,
)
from pipeline.store import Study, write_atomic

MODELS = ("ca", "dem")
MODEL_NAMES = {"ca": "CA", "dem": "DEM"}
TARGET_HALFWIDTH = 0.05
NO_DEM = "no DEM data yet"


# -- the CA -> DEM mapping ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Mapping:
    """``D_dem = a D_ca + b``, ``mu_dem = c mu_ca + e``; ``source`` says where it came from."""

    a: float = 1.0
    b: float = 0.0
    c: float = 1.0
    e: float = 0.0
    source: str = "identity (the study has no CA -> DEM mapping)"

    def to_ca(self, D, mu):
        return (np.asarray(D, float) - self.b) / self.a, (np.asarray(mu, float) - self.e) / self.c

    def to_dem(self, D, mu):
        return self.a * np.asarray(D, float) + self.b, self.c * np.asarray(mu, float) + self.e


def load_mapping(study: Study) -> Mapping:
    """The mapping of the study's meta key ``refine`` (identity when absent or malformed)."""
    refine = study.get_meta("refine")
    try:
        m = refine["mapping"]
        a, b = float(m["D"]["scale"]), float(m["D"]["offset"])
        c, e = float(m["mu"]["scale"]), float(m["mu"]["offset"])
    except (TypeError, KeyError, ValueError):
        return Mapping()
    if not all(math.isfinite(v) for v in (a, b, c, e)) or a == 0 or c == 0:
        return Mapping()
    return Mapping(a, b, c, e, source="the study's refine mapping")


# -- tables ---------------------------------------------------------------------------------------
def points_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per point (model, variant, D, mu): outcome counts, P_jam with its Wilson interval, means
    with s.e.m., total CPU seconds and the CPU seconds per realization (mean, s.e.m.)."""
    if df.empty:
        return pd.DataFrame(
            columns=["model", "variant", "D", "mu", "runs", "p_jam", "p_jam_low", "p_jam_high"]
        )
    t = point_table(df, ["model", "variant", "D", "mu"])
    g = df.groupby(["model", "variant", "D", "mu"], sort=True)["cpu_s"]
    per = g.agg(cpu_per_run="mean", cpu_per_run_sem="sem").reset_index()
    return t.merge(per, on=["model", "variant", "D", "mu"], how="left")


def transition_fits(points: pd.DataFrame) -> pd.DataFrame:
    """Logistic fits of P_jam(D) per (model, variant, mu) (:func:`pipeline.stats.fit_transition`).

    ``usable`` marks fits with a finite, positive D50 standard error: a fit to completely
    separated data (P_jam jumps from 1 to 0 between two grid widths) has width -> 0 and no
    error estimate; then D50 comes from :func:`pipeline.stats.interpolated_transition`
    (``method`` "interpolated", width NaN) when the data fall through 0.5 with an error band,
    and the row is left out of the comparisons otherwise.
    """
    rows = []
    for (model, variant, mu), g in points.groupby(["model", "variant", "mu"], sort=True):
        g = g.sort_values("D")
        n = (g["runs"] - g["n_unstable"]).to_numpy(float)
        Dg, kg = g["D"].to_numpy(float), g["n_jammed"].to_numpy(float)
        f = fit_transition(Dg, kg, n)
        se = f["D50_se"]
        usable = bool(f["ok"] and math.isfinite(se) and se > 0)
        method = "logistic" if usable else ""
        if not usable:  # too sharp to fit: where the measured curve falls through 0.5
            it = interpolated_transition(Dg, kg, n)
            if it["ok"] and it["D50_se"] > 0:
                f = {**f, "D50": it["D50"], "D50_se": it["D50_se"]}
                usable, method = True, "interpolated"
        rows.append(
            {
                "model": model,
                "variant": variant,
                "mu": mu,
                "n_D": len(g),
                "runs": int(g["runs"].sum()),
                "cpu_s": float(g["cpu_s"].sum()),
                **f,
                "usable": usable,
                "method": method,
            }
        )
    cols = ["model", "variant", "mu", "n_D", "runs", "cpu_s", "D50", "D50_se", "width"]
    empty = pd.DataFrame(columns=[*cols, "width_se", "ok", "usable", "method"])
    return pd.DataFrame(rows) if rows else empty


def _bracket(xs: np.ndarray, x: float):
    """(i0, i1, w) with x = (1 - w) xs[i0] + w xs[i1], or None outside [xs[0], xs[-1]]."""
    tol = 1e-9
    if x < xs[0] - tol or x > xs[-1] + tol:
        return None
    i1 = int(np.clip(np.searchsorted(xs, x), 0, xs.size - 1))
    if abs(xs[i1] - x) <= tol or i1 == 0:
        return i1, i1, 0.0
    i0 = i1 - 1
    return i0, i1, float((x - xs[i0]) / (xs[i1] - xs[i0]))


def interpolate_grid(table: pd.DataFrame, col: str, D: float, mu: float) -> float:
    """Bilinear value of ``col`` of a (D, mu) point table at (D, mu); NaN outside the grid."""
    piv = table.pivot_table(index="mu", columns="D", values=col)
    Ds, mus, z = piv.columns.to_numpy(float), piv.index.to_numpy(float), piv.to_numpy(float)
    bd, bm = _bracket(Ds, D), _bracket(mus, mu)
    if bd is None or bm is None:
        return math.nan
    (d0, d1, wd), (m0, m1, wm) = bd, bm
    return float(
        (1 - wm) * ((1 - wd) * z[m0, d0] + wd * z[m0, d1])
        + wm * ((1 - wd) * z[m1, d0] + wd * z[m1, d1])
    )


def pjam_comparison(ca: pd.DataFrame, dem: pd.DataFrame, mapping: Mapping) -> pd.DataFrame:
    """Per DEM point: its P_jam, the CA's at the mapped point, and DEM - CA with Newcombe's
    interval ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2) .. d + sqrt((u1 - p1)^2 + (p2 - l2)^2)``."""
    rows = []
    for _, r in dem.sort_values(["mu", "D"]).iterrows():
        Dc, mc = mapping.to_ca(r["D"], r["mu"])
        pc = {k: interpolate_grid(ca, k, float(Dc), float(mc)) for k in ("p_jam", "p_jam_low")}
        pc["p_jam_high"] = interpolate_grid(ca, "p_jam_high", float(Dc), float(mc))
        p1, l1, u1 = r["p_jam"], r["p_jam_low"], r["p_jam_high"]
        p2, l2, u2 = pc["p_jam"], pc["p_jam_low"], pc["p_jam_high"]
        d = p1 - p2
        rows.append(
            {
                "D": r["D"],
                "mu": r["mu"],
                "D_ca": float(Dc),
                "mu_ca": float(mc),
                "p_dem": p1,
                "p_dem_low": l1,
                "p_dem_high": u1,
                "runs_dem": int(r["runs"]),
                "cpu_s_dem": float(r["cpu_s"]),
                "p_ca": p2,
                "p_ca_low": l2,
                "p_ca_high": u2,
                "dp": d,
                "dp_low": d - math.hypot(p1 - l1, u2 - p2),
                "dp_high": d + math.hypot(u1 - p1, p2 - l2),
            }
        )
    return pd.DataFrame(rows)


def _interp_line(x: np.ndarray, y: np.ndarray, at: float) -> float:
    if x.size == 0 or at < x.min() - 1e-9 or at > x.max() + 1e-9:
        return math.nan
    return float(np.interp(at, x, y))


def d50_comparison(fits: pd.DataFrame, mapping: Mapping) -> pd.DataFrame:
    """Per DEM friction (base scene, fitted): D50 of the DEM and of the CA at the mapped friction.

    ``D50_ca`` is in CA units, ``D50_ca_mapped = a D50_ca + b`` in DEM units, ``dD50`` is
    DEM - mapped CA with ``se = sqrt(s_dem^2 + a^2 s_ca^2)``.
    """
    base = fits[(fits["variant"] == "") & fits["usable"].astype(bool)]
    ca = base[base["model"] == "ca"].sort_values("mu")
    dem = base[base["model"] == "dem"].sort_values("mu")
    x = ca["mu"].to_numpy(float)
    rows = []
    for _, r in dem.iterrows():
        mc = float(mapping.to_ca(0.0, r["mu"])[1])
        D50c = _interp_line(x, ca["D50"].to_numpy(float), mc)
        sec = _interp_line(x, ca["D50_se"].to_numpy(float), mc)
        cpu_ca = _interp_line(x, ca["cpu_s"].to_numpy(float), mc)
        mapped = mapping.a * D50c + mapping.b
        rows.append(
            {
                "mu": r["mu"],
                "mu_ca": mc,
                "D50_dem": r["D50"],
                "D50_dem_se": r["D50_se"],
                "cpu_s_dem": r["cpu_s"],
                "D50_ca": D50c,
                "D50_ca_se": sec,
                "cpu_s_ca": cpu_ca,
                "D50_ca_mapped": mapped,
                "dD50": r["D50"] - mapped,
                "dD50_se": math.hypot(r["D50_se"], mapping.a * sec),
            }
        )
    cols = ["mu", "mu_ca", "D50_dem", "D50_dem_se", "D50_ca", "D50_ca_se", "dD50", "dD50_se"]
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=cols)


def fit_calibration(cal: pd.DataFrame, iterations: int = 50) -> dict:
    """Weighted line ``D50_dem = slope D50_ca + intercept`` through the rows of ``cal``.

    Effective-variance weights ``1 / (s_dem^2 + slope^2 s_ca^2)`` (Orear, Am. J. Phys. 50, 912,
    1982), iterated to a fixed slope; standard errors from ``(X^T W X)^-1`` (absolute sigma);
    ``chi2`` and ``dof = n - 2``. Fewer than two usable rows give NaNs.
    """
    out = {k: math.nan for k in ("slope", "slope_se", "intercept", "intercept_se", "chi2")}
    out.update(n=0, dof=0)
    if cal.empty:
        return out
    x, y = cal["D50_ca"].to_numpy(float), cal["D50_dem"].to_numpy(float)
    sx, sy = cal["D50_ca_se"].to_numpy(float), cal["D50_dem_se"].to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(sx) & np.isfinite(sy) & (sy > 0)
    x, y, sx, sy = x[ok], y[ok], sx[ok], sy[ok]
    out["n"] = int(x.size)
    if x.size < 2 or np.ptp(x) == 0:
        return out
    slope = 1.0
    X = np.column_stack([x, np.ones_like(x)])
    for _ in range(iterations):
        w = 1.0 / (sy**2 + slope**2 * sx**2)
        A = X.T @ (w[:, None] * X)
        beta = np.linalg.solve(A, X.T @ (w * y))
        done = abs(beta[0] - slope) < 1e-12
        slope = float(beta[0])
        if done:
            break
    cov = np.linalg.inv(A)
    resid = y - X @ beta
    out.update(
        slope=float(beta[0]),
        intercept=float(beta[1]),
        slope_se=float(math.sqrt(cov[0, 0])),
        intercept_se=float(math.sqrt(cov[1, 1])),
        chi2=float(np.sum(w * resid**2)),
        dof=int(x.size - 2),
    )
    return out


def convergence(df: pd.DataFrame, max_points: int = 3) -> dict[str, pd.DataFrame]:
    """Wilson half-width of P_jam against cumulative CPU seconds, realization by realization.

    For each model, the base-scene points with the most realizations (ties: P_jam nearest 0.5),
    realizations taken in (seed, r) order, unstable ones counted in the CPU time but not in n.
    Returns ``label -> DataFrame(n, cpu_s, halfwidth, p_jam)``.
    """
    out = {}
    for model in MODELS:
        d = df[(df["model"] == model) & (df["variant"] == "")]
        if d.empty:
            continue
        stats = []
        for key, g in d.groupby(["D", "mu"]):
            ok = g["outcome"] != UNSTABLE
            p = float((g["outcome"][ok] == JAMMED).mean()) if ok.any() else math.nan
            stats.append((-len(g), abs(p - 0.5) if math.isfinite(p) else 1.0, key))
        for _, _, (D, mu) in sorted(stats)[:max_points]:
            g = d[(d["D"] == D) & (d["mu"] == mu)].sort_values(["seed", "r"])
            ok = (g["outcome"] != UNSTABLE).to_numpy()
            jam = (g["outcome"] == JAMMED).to_numpy()
            n = np.cumsum(ok)
            k = np.cumsum(jam & ok)
            lo, hi = wilson(k, n)
            c = pd.DataFrame(
                {
                    "n": n,
                    "cpu_s": np.cumsum(g["cpu_s"].to_numpy(float)),
                    "halfwidth": (np.asarray(hi) - np.asarray(lo)) / 2,
                    "p_jam": np.where(n > 0, k / np.maximum(n, 1), np.nan),
                }
            )
            out[f"{MODEL_NAMES[model]} D={D:g} mu={mu:g}"] = c[n > 0].reset_index(drop=True)
    return out


def runs_for_halfwidth(h: float = TARGET_HALFWIDTH, p: float = 0.5, z: float = Z95) -> int:
    """Smallest n whose Wilson interval at P_jam = p has half-width at most h."""
    n = np.arange(1, 2_000_001, dtype=float)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return int(n[np.argmax(half <= h)])


def cost_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per model: realizations, CPU s, CPU s per realization (mean, s.e.m.) and the CPU seconds
    one point costs at the target precision (P_jam = 0.5, Wilson half-width TARGET_HALFWIDTH)."""
    n_star = runs_for_halfwidth()
    rows = []
    for model in MODELS:
        c = df.loc[df["model"] == model, "cpu_s"].to_numpy(float)
        if c.size == 0:
            continue
        mean = float(c.mean())
        sem = float(c.std(ddof=1) / math.sqrt(c.size)) if c.size > 1 else math.nan
        rows.append(
            {
                "model": model,
                "points": int(df.loc[df["model"] == model, "point_id"].nunique()),
                "realizations": int(c.size),
                "cpu_s": float(c.sum()),
                "cpu_per_run": mean,
                "cpu_per_run_sem": sem,
                "runs_for_target": n_star,
                "cpu_for_target": n_star * mean,
                "cpu_for_target_sem": n_star * sem,
            }
        )
    t = pd.DataFrame(rows)
    if {"ca", "dem"} <= set(t.get("model", [])):
        ca = t[t["model"] == "ca"].iloc[0]
        dem = t[t["model"] == "dem"].iloc[0]
        ratio = dem["cpu_per_run"] / ca["cpu_per_run"]
        rel = math.hypot(
            dem["cpu_per_run_sem"] / dem["cpu_per_run"], ca["cpu_per_run_sem"] / ca["cpu_per_run"]
        )
        t["dem_over_ca"] = [ratio, ratio]
        t["dem_over_ca_se"] = [ratio * rel, ratio * rel]
    return t


# -- the jammed DEM snapshot ----------------------------------------------------------------------
def rerun_realization(study: Study, point_id: int, seed: int, r: int, **run_kw):
    """Re-run the stored realization (point, seed, r) exactly, returning the model's result.

    Parameters are rebuilt from the point's stored JSON; the seed state is
    ``realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]``.
    """
    from clog.rng import realization_seeds
    from pipeline.models import get_model
    from pipeline.sweep import seeding_key

    pts = study.points()
    row = pts[pts["point_id"] == point_id].iloc[0]
    model = row["model"]
    params = get_model(model).params(**json.loads(row["params"]))
    state = realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]
    if model == "dem":
        import dem

        return params, dem.run_realization(params, state, **run_kw)
    import ca

    return params, ca.run_realization(params, state, **run_kw)


def _pick_jammed(df: pd.DataFrame, model: str):
    """The jammed base-scene realization at the widest D (largest arch, first seed and r)."""
    d = df[(df["model"] == model) & (df["variant"] == "") & (df["outcome"] == JAMMED)]
    if d.empty:
        return None
    d = d.sort_values(["D", "arch_size", "seed", "r"], ascending=[False, False, True, True])
    return d.iloc[0]


# -- formatting -----------------------------------------------------------------------------------
def _digits(u: float) -> int:
    if not math.isfinite(u) or u <= 0:
        return 3
    return max(0, 1 - int(math.floor(math.log10(u))))


def pm(v, u) -> str:
    """``v +- u`` rounded to the two significant digits of ``u``."""
    v, u = float(v), float(u)
    if not math.isfinite(v):
        return "n/a"
    if not math.isfinite(u):
        return f"{v:.4g} ± n/a"
    k = _digits(u)
    return f"{v:.{k}f} ± {u:.{k}f}"


def ci(p, lo, hi) -> str:
    """``p [lo, hi]`` with three decimals."""
    p, lo, hi = float(p), float(lo), float(hi)
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.3f} [{lo:.3f}, {hi:.3f}]"


def _cpu(v) -> str:
    v = float(v)
    return "n/a" if not math.isfinite(v) else (f"{v:.3g}" if v < 1000 else f"{v:.0f}")


def _display_points(t: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "model": t["model"].map(MODEL_NAMES),
            "variant": t["variant"].replace("", "base"),
            "D": t["D"].map("{:g}".format),
            "mu": t["mu"].map("{:g}".format),
            "runs": t["runs"],
            "jammed / flowed / timeout / unstable": [
                f"{a} / {b} / {c} / {d}"
                for a, b, c, d in zip(
                    t["n_jammed"], t["n_flowed"], t["n_timeout"], t["n_unstable"], strict=True
                )
            ],
            "P_jam [95% Wilson]": [
                ci(p, lo, hi)
                for p, lo, hi in zip(t["p_jam"], t["p_jam_low"], t["p_jam_high"], strict=True)
            ],
            "mean N_out ± 1.96 sem": [
                pm(v, Z95 * s) for v, s in zip(t["n_out_mean"], t["n_out_sem"], strict=True)
            ],
            "mean remaining ± 1.96 sem": [
                pm(v, Z95 * s) for v, s in zip(t["remaining_mean"], t["remaining_sem"], strict=True)
            ],
            "CPU s": t["cpu_s"].map(_cpu),
        }
    )


def _display_fits(f: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "model": f["model"].map(MODEL_NAMES),
            "variant": f["variant"].replace("", "base"),
            "mu": f["mu"].map("{:g}".format),
            "D values": f["n_D"],
            "runs": f["runs"],
            "D50 ± 1 se": [
                (pm(v, s) + (" (interpolated: too sharp to fit)" if how == "interpolated" else ""))
                if use
                else (f"{v:.3g} (a jump between grid widths; no error)" if ok else "not bracketed")
                for v, s, ok, use, how in zip(
                    f["D50"], f["D50_se"], f["ok"], f["usable"], f["method"], strict=True
                )
            ],
            "width ± 1 se": [
                pm(v, s) if ok and how == "logistic" else "n/a"
                for v, s, ok, how in zip(
                    f["width"], f["width_se"], f["ok"], f["method"], strict=True
                )
            ],
            "CPU s": f["cpu_s"].map(_cpu),
        }
    )


# -- the report -----------------------------------------------------------------------------------
@dataclasses.dataclass
class _Section:
    title: str
    text: str = ""  # already-escaped HTML
    figure: Path | None = None
    tables: list = dataclasses.field(default_factory=list)  # (caption, display df, csv path)


def _panels(n: int = 2, figsize=(11, 4.3)):
    fig, axes = figures.plt.subplots(1, n, figsize=figsize, constrained_layout=True)
    return fig, np.atleast_1d(axes)


def _no_data(ax, text: str = NO_DEM):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=12)
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def _ca_prediction_on_dem_axes(ax, ca_fits: pd.DataFrame, dem_mus, mapping: Mapping, Ds):
    """Dashed: the CA's logistic at the mapped friction in DEM units (D50 -> a D50 + b)."""
    base = ca_fits[(ca_fits["variant"] == "") & ca_fits["usable"].astype(bool)].sort_values("mu")
    x = base["mu"].to_numpy(float)
    grid = np.linspace(min(Ds), max(Ds), 200)
    for i, m in enumerate(dem_mus):
        mc = float(mapping.to_ca(0.0, m)[1])
        d50 = _interp_line(x, base["D50"].to_numpy(float), mc)
        w = _interp_line(x, base["width"].to_numpy(float), mc)
        if math.isfinite(d50) and math.isfinite(w):
            ax.plot(
                grid,
                logistic(grid, mapping.a * d50 + mapping.b, abs(mapping.a) * w),
                "--",
                color=f"C{i % 10}",
                lw=1,
                label=rf"CA mapped, $\mu$ = {m:g}",
            )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def _fits_by_mu(fits: pd.DataFrame, model: str) -> dict:
    f = fits[(fits["model"] == model) & (fits["variant"] == "") & fits["usable"].astype(bool)]
    return {float(r["mu"]): r.to_dict() for _, r in f.iterrows()}


def _save_fig(fig, path: Path) -> Path:
    ax = fig.axes[0]
    figures.save(ax, path)
    return path


def _write_csv(path: Path, table: pd.DataFrame) -> Path:
    return write_atomic(path, lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))


def build_report(study_path, out_dir=None) -> Path:
    """Build the report of the study at ``study_path``; returns the path of ``report.html``.

    Raises :class:`ClogError` when the study has no CA screen.
    """
    study_path = Path(study_path)
    out = Path(out_dir) if out_dir is not None else study_path / "report"
    t0 = time.perf_counter()
    with Study.open(study_path) as study:
        df = study.realizations()
        mapping = load_mapping(study)
        meta = {k: study.get_meta(k) for k in ("created_by", "screen", "refine")}
        if df[(df["model"] == "ca") & (df["variant"] == "")].empty:
            raise ClogError(f"study {str(study_path)!r} has no CA screen; run clog screen first")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ClogError(f"cannot create report folder {str(out)!r}: {exc.strerror}") from None
        pts = points_table(df)
        fits = transition_fits(pts)
        sections = _sections(study, df, pts, fits, mapping, out)
    html_path = out / "report.html"
    body = _html(study_path, meta, mapping, sections, time.perf_counter() - t0)
    write_atomic(html_path, lambda tmp: tmp.write_text(body, encoding="utf-8"))
    return html_path


def _sections(study, df, pts, fits, mapping: Mapping, out: Path) -> list[_Section]:
    base = pts[pts["variant"] == ""]
    tab = {m: base[base["model"] == m] for m in MODELS}
    has_dem = not tab["dem"].empty
    S: list[_Section] = []

    def cpu_of(model, t=None):
        t = tab[model] if t is None else t
        runs, cpu = int(t["runs"].sum()), _cpu(t["cpu_s"].sum())
        return f"{MODEL_NAMES[model]}: {runs} realizations, {cpu} CPU s"

    def side_by_side(name, title, plot, text, **kw):
        fig, axes = _panels()
        for ax, model in zip(axes, MODELS, strict=True):
            if tab[model].empty:
                _no_data(ax)
                ax.set_title(f"{MODEL_NAMES[model]}")
                continue
            plot(tab[model], ax, model, **kw)
        path = _save_fig(fig, out / f"{name}.png")
        runs = "; ".join(cpu_of(m) for m in MODELS if not tab[m].empty)
        S.append(_Section(title, html.escape(f"{text} Data: {runs}."), path))

    def p_vs_d(t, ax, model):
        figures.pjam_vs_D(
            t, ax=ax, fits=_fits_by_mu(fits, model), title=f"{MODEL_NAMES[model]}: P_jam vs D"
        )
        if model == "dem":
            _ca_prediction_on_dem_axes(
                ax, fits[fits["model"] == "ca"], figures.pick(t["mu"]), mapping, t["D"]
            )

    side_by_side(
        "pjam_vs_D",
        "P_jam against D at fixed friction (seed study Fig. 3)",
        p_vs_d,
        "Markers: P_jam with its 95 % Wilson interval; solid lines: the maximum-likelihood logistic"
        " 1/(1 + exp((D - D50)/w)) of each friction (where its D50 has an error estimate);"
        " dashed (DEM panel): the CA's logistic at the"
        f" mapped friction, mapped to DEM units ({mapping.source}).",
    )
    side_by_side(
        "nout_vs_D",
        "Mean grains out against D (seed study Fig. 2)",
        lambda t, ax, m: figures.nout_vs_D(t, ax=ax, title=f"{MODEL_NAMES[m]}: N_out vs D"),
        "Mean number of grains that left the silo, 95 % intervals (1.96 s.e.m.).",
    )
    side_by_side(
        "nout_vs_mu",
        "Mean grains out against friction for several D (seed study Fig. 5)",
        lambda t, ax, m: figures.nout_vs_mu(t, ax=ax, title=f"{MODEL_NAMES[m]}: N_out vs mu"),
        "Mean number of grains that left the silo, 95 % intervals (1.96 s.e.m.).",
    )
    side_by_side(
        "pjam_vs_mu",
        "P_jam against friction for several D (seed study Fig. 6)",
        lambda t, ax, m: figures.pjam_vs_mu(t, ax=ax, title=f"{MODEL_NAMES[m]}: P_jam vs mu"),
        "P_jam with its 95 % Wilson interval.",
    )
    side_by_side(
        "remaining_vs_mu",
        "Grains remaining after a fixed time against friction (seed study Fig. 7)",
        lambda t, ax, m: figures.remaining_vs_mu(
            t, ax=ax, title=f"{MODEL_NAMES[m]}: remaining vs mu"
        ),
        "Mean grains still in the silo at the model's fixed observation time (CA: the end of the"
        " run; DEM: the scene's t_remaining after opening), 95 % intervals.",
    )
    S.append(_variants_section(pts, out))
    S.append(_transition_section(pts, fits, mapping, out))
    S.append(_snapshot_section(study, df, out))
    S.extend(_comparison_sections(pts, fits, mapping, out, has_dem))
    S.append(_cost_section(df, out))
    tables = [
        ("Every point", _display_points(pts), _write_csv(out / "points.csv", pts)),
        ("Transition fits", _display_fits(fits), _write_csv(out / "fits.csv", fits)),
    ]
    S.append(_Section("Tables", "", None, tables))
    return S


def _variants_section(pts, out: Path) -> _Section:
    title = "Scene variants side by side (seed study Fig. 4)"
    models = [m for m in MODELS if (pts.loc[pts["model"] == m, "variant"] != "").any()]
    if not models:
        return _Section(title, "The study has no scene variants (radius noise, agitation, ...).")
    fig, axes = figures.plt.subplots(
        2, len(models), figsize=(5.5 * len(models), 8), constrained_layout=True, squeeze=False
    )
    texts = []
    for j, m in enumerate(models):
        t = pts[pts["model"] == m]
        var_mus = t.loc[t["variant"] != "", "mu"]
        mu = float(var_mus.value_counts().idxmax())
        figures.variants_vs_D(t, mu, "n_out_mean", ax=axes[0, j], title=f"{MODEL_NAMES[m]}")
        figures.variants_vs_D(t, mu, "p_jam", ax=axes[1, j], title=f"{MODEL_NAMES[m]}")
        names = sorted(set(t["variant"]) - {""})
        sub = t[np.isclose(t["mu"], mu)]
        texts.append(
            f"{MODEL_NAMES[m]} at mu = {mu:g}: variants {', '.join(names)}"
            f" ({int(sub['runs'].sum())} realizations, {_cpu(sub['cpu_s'].sum())} CPU s)"
        )
    path = _save_fig(fig, out / "variants.png")
    text = "Mean N_out (top) and P_jam (bottom) against D, 95 % intervals. " + "; ".join(texts)
    return _Section(title, html.escape(text + "."), path)


def _transition_section(pts, fits, mapping: Mapping, out: Path) -> _Section:
    ca = pts[(pts["model"] == "ca") & (pts["variant"] == "")]
    base = fits[(fits["variant"] == "") & fits["usable"].astype(bool)]
    lines = {}
    c = base[base["model"] == "ca"].sort_values("mu")
    lines["CA D50"] = pd.DataFrame(
        {"mu": c["mu"].to_numpy(float), "D50": c["D50"].to_numpy(float), "D50_se": c["D50_se"]}
    )
    d = base[base["model"] == "dem"].sort_values("mu")
    if not d.empty:
        Dc, mc = mapping.to_ca(d["D50"], d["mu"])
        lines["DEM D50 (mapped to CA units)"] = pd.DataFrame(
            {"mu": mc, "D50": Dc, "D50_se": d["D50_se"].to_numpy(float) / abs(mapping.a)}
        )
    ax = figures.pjam_heatmap(ca, d50=lines, title="CA P_jam map and the transition lines D50(mu)")
    path = out / "transition.png"
    figures.save(ax, path)
    text = (
        f"Colour: the CA's P_jam ({int(ca['runs'].sum())} realizations, {_cpu(ca['cpu_s'].sum())}"
        f" CPU s). Points: D50 with 1 s.e. from the logistic fit per friction; {len(c)} CA rows"
        f" and {len(d)} DEM rows bracket the transition. DEM values are mapped to CA units by"
        f" {mapping.source} (D_ca = (D_dem - {mapping.b:g}) / {mapping.a:g},"
        f" mu_ca = (mu_dem - {mapping.e:g}) / {mapping.c:g})."
    )
    if (pts["model"] == "dem").sum() == 0:
        text += f" DEM: {NO_DEM}."
    elif d.empty:
        text += " No DEM friction has a fitted D50 with an error estimate yet."
    return _Section("Transition line D50(mu) on the CA map", html.escape(text), path)


def _snapshot_section(study, df, out: Path) -> _Section:
    """Fig. 8: a jammed realization of each model re-run from its stored seed, side by side."""
    title = "Jammed outlets: the arch and the contact forces (seed study Fig. 8)"
    fig, axes = _panels(figsize=(11, 6.4))
    texts = []
    for ax, model in zip(axes, MODELS, strict=True):
        texts.append(_snapshot_panel(study, df, model, ax))
    path = _save_fig(fig, out / "arch.png")
    return _Section(title, html.escape(" ".join(texts)), path)


def _snapshot_panel(study, df, model: str, ax) -> str:
    name = MODEL_NAMES[model]
    if df[df["model"] == model].empty:
        _no_data(ax)
        return f"{name}: {NO_DEM}."
    row = _pick_jammed(df, model)
    if row is None:
        _no_data(ax, f"no {name} realization jammed")
        return f"{name}: no realization of the base scene jammed in this study."
    kw = {"snapshot": True} if model == "dem" else {"record": True}
    t0 = time.thread_time()
    try:
        _, res = rerun_realization(
            study, int(row["point_id"]), int(row["seed"]), int(row["r"]), **kw
        )
    except (TypeError, ValueError) as exc:  # parameters stored by another code version
        _no_data(ax, f"{name}: cannot re-run")
        return f"{name}: the realization could not be re-run ({exc})."
    cpu = time.thread_time() - t0
    where = f"D = {row['D']:g}, mu = {row['mu']:g}, seed {row['seed']}, r {row['r']}"
    same = "same" if int(res.n_out) == int(row["n_out"]) else "DIFFERENT"
    if model == "dem":
        from pipeline.show import dem_snap

        snap = dem_snap(res.snapshot)
        arch = np.asarray(res.arch, int)
        figures.grains(snap, arch, ax=ax, title=f"DEM {where}")
        detail = (
            f"{int(snap['alive'].sum())} grains remain, the arch (red) has {arch.size} grains;"
            " black segments join touching grains (and a grain to the wall it touches), width"
            " proportional to the normal force."
        )
    else:
        import ca

        ca.plot_state(res, ax=ax)
        ax.set_title(f"CA {where}")
        detail = f"{res.remaining} grains remain, the arch has {res.arch_size} sites."
    return (
        f"{name}: realization r = {row['r']} of seed {row['seed']} at D = {row['D']:g},"
        f" mu = {row['mu']:g}, re-run from its stored seed in {cpu:.3g} CPU s ({same} N_out as"
        f" stored: {row['n_out']}); {detail}"
    )


def _comparison_sections(pts, fits, mapping: Mapping, out: Path, has_dem: bool):
    title = "How well the CA predicts the DEM"
    if not has_dem:
        return [_Section(title, f"{NO_DEM}.")]
    base = pts[pts["variant"] == ""]
    comp = pjam_comparison(base[base["model"] == "ca"], base[base["model"] == "dem"], mapping)
    d50 = d50_comparison(fits, mapping)
    fit = fit_calibration(d50)
    fig, axes = _panels(3, figsize=(15, 4.5))
    figures.pjam_difference(comp, ax=axes[0])
    if d50.empty:
        for ax in axes[1:]:
            _no_data(ax, "no friction where both models\nhave a fitted D50 with an error")
    else:
        figures.d50_difference(d50, ax=axes[1])
        figures.d50_calibration(d50, fit, ax=axes[2])
    path = _save_fig(fig, out / "ca_vs_dem.png")
    fit_t = pd.DataFrame([{**fit, "a_study": mapping.a, "b_study": mapping.b}])
    tables = [
        (
            "P_jam per DEM point against the CA at the mapped point",
            pd.DataFrame(
                {
                    "D": comp["D"].map("{:g}".format),
                    "mu": comp["mu"].map("{:g}".format),
                    "mapped CA point (D, mu)": [
                        f"({a:.3g}, {b:.3g})"
                        for a, b in zip(comp["D_ca"], comp["mu_ca"], strict=True)
                    ],
                    "DEM P_jam [95%]": [
                        ci(*v)
                        for v in zip(
                            comp["p_dem"], comp["p_dem_low"], comp["p_dem_high"], strict=True
                        )
                    ],
                    "CA P_jam [95%]": [
                        ci(*v)
                        for v in zip(comp["p_ca"], comp["p_ca_low"], comp["p_ca_high"], strict=True)
                    ],
                    "DEM - CA [95% Newcombe]": [
                        ci(*v)
                        for v in zip(comp["dp"], comp["dp_low"], comp["dp_high"], strict=True)
                    ],
                    "DEM runs": comp["runs_dem"],
                    "DEM CPU s": comp["cpu_s_dem"].map(_cpu),
                }
            ),
            _write_csv(out / "pjam_comparison.csv", comp),
        ),
        (
            "D50 per DEM friction",
            pd.DataFrame(
                {
                    "mu (DEM)": d50["mu"].map("{:g}".format),
                    "mu (CA)": d50["mu_ca"].map("{:.3g}".format),
                    "DEM D50 ± 1 se": [
                        pm(*v) for v in zip(d50["D50_dem"], d50["D50_dem_se"], strict=True)
                    ],
                    "CA D50 ± 1 se [CA units]": [
                        pm(*v) for v in zip(d50["D50_ca"], d50["D50_ca_se"], strict=True)
                    ],
                    "DEM - mapped CA ± 1 se": [
                        pm(*v) for v in zip(d50["dD50"], d50["dD50_se"], strict=True)
                    ],
                    "DEM CPU s": d50.get("cpu_s_dem", pd.Series(dtype=float)).map(_cpu),
                    "CA CPU s": d50.get("cpu_s_ca", pd.Series(dtype=float)).map(_cpu),
                }
            ),
            _write_csv(out / "d50_comparison.csv", d50),
        ),
        ("Calibration fit", pd.DataFrame(), _write_csv(out / "calibration.csv", fit_t)),
    ]
    n_close = int(((comp["dp_low"] <= 0) & (comp["dp_high"] >= 0)).sum()) if len(comp) else 0
    if fit["n"] >= 2 and math.isfinite(fit["slope"]):
        chi = f"chi^2 = {fit['chi2']:.3g} for {fit['dof']} degrees of freedom"
        fit_text = (
            f"Weighted least squares D50_dem = slope x D50_ca + intercept over {fit['n']} frictions"
            f" (effective variance s_dem^2 + slope^2 s_ca^2, 1 s.e.): slope = "
            f"{pm(fit['slope'], fit['slope_se'])}, intercept ="
            f" {pm(fit['intercept'], fit['intercept_se'])} grain diameters, {chi}; the study's"
            f" mapping has a = {mapping.a:g}, b = {mapping.b:g}."
        )
    else:
        fit_text = (
            f"The calibration line needs at least two frictions where both models bracket the"
            f" transition; this study has {fit['n']}."
        )
    text = (
        f"Left: DEM minus CA P_jam at each DEM point with Newcombe's 95 % interval; {n_close} of"
        f" {len(comp)} intervals contain 0. Middle: DEM D50 minus the CA's D50 mapped to DEM"
        " units (a D50_ca + b), 1 s.e. Right: D50 of the DEM against the CA's D50 at the"
        f" friction mapped by {mapping.source}. {fit_text} The friction scale itself is taken"
        " from the mapping, not fitted: for a D50_ca(mu) line that is linear (or a power law)"
        " in mu, a D50_ca(c mu) + b cannot separate a from c."
    )
    return [_Section(title, html.escape(text), path, tables)]


def _cost_section(df, out: Path) -> _Section:
    conv = convergence(df)
    cost = cost_table(df)
    ax = figures.error_vs_cpu(conv)
    path = out / "error_vs_cpu.png"
    figures.save(ax, path)
    conv_all = (
        pd.concat([c.assign(curve=label) for label, c in conv.items()], ignore_index=True)
        if conv
        else pd.DataFrame(columns=["curve", "n", "cpu_s", "halfwidth", "p_jam"])
    )
    n_star = runs_for_halfwidth()
    disp = pd.DataFrame(
        {
            "model": cost["model"].map(MODEL_NAMES),
            "points": cost["points"],
            "realizations": cost["realizations"],
            "CPU s": cost["cpu_s"].map(_cpu),
            "CPU s per realization ± 1 sem": [
                pm(*v) for v in zip(cost["cpu_per_run"], cost["cpu_per_run_sem"], strict=True)
            ],
            f"CPU s for one point at ±{TARGET_HALFWIDTH} ({n_star} runs)": [
                pm(*v) for v in zip(cost["cpu_for_target"], cost["cpu_for_target_sem"], strict=True)
            ],
        }
    )
    text = (
        "The 95 % Wilson half-width of P_jam at the points with the most realizations, against the"
        " CPU seconds spent on them (cumulative, in realization order); dotted lines fall as"
        f" 1/sqrt(n). One point at P_jam = 0.5 needs {n_star} realizations for a half-width of"
        f" {TARGET_HALFWIDTH}."
    )
    if "dem_over_ca" in cost:
        r = cost["dem_over_ca"].iloc[0]
        text += (
            f" A DEM realization costs {pm(r, cost['dem_over_ca_se'].iloc[0])} times a CA"
            " realization (CPU s per realization, 1 s.e.)."
        )
    else:
        text += f" DEM: {NO_DEM}."
    tables = [
        ("Run time", disp, _write_csv(out / "cost.csv", cost)),
        ("", pd.DataFrame(), _write_csv(out / "convergence.csv", conv_all)),
    ]
    return _Section("Error against run time", html.escape(text), path, tables)


_CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 2em auto; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
img { max-width: 100%; } table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
p.caption { max-width: 60em; } .files { font-size: 0.85em; color: #555; }
"""


def _html(study_path: Path, meta: dict, mapping: Mapping, sections, build_s: float) -> str:
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>clog report: {esc(study_path.name)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>clog report: {esc(str(study_path))}</h1>",
        "<p>",
        f"Written by {esc(str(meta.get('created_by') or 'clog'))};"
        f" CA -> DEM mapping: {esc(mapping.source)} (D_dem = {mapping.a:g} D_ca + {mapping.b:g},"
        f" mu_dem = {mapping.c:g} mu_ca + {mapping.e:g}). Intervals are 95 % unless marked"
        " (Wilson for P_jam, 1.96 s.e.m. for means, 1 s.e. for fitted D50 and widths)."
        f" Report built in {build_s:.1f} s.",
        "</p>",
    ]
    settings = []
    for key in ("screen", "refine"):
        if meta.get(key) is not None:
            value = {k: v for k, v in meta[key].items() if k != "fits"}  # fits: in fits.csv
            text = json.dumps(value, sort_keys=True, default=str)
            settings.append(f"<p class='files'>{esc(key)}: <code>{esc(text)}</code></p>")
    if settings:
        parts += ["<details><summary>study settings</summary>", *settings, "</details>"]
    for s in sections:
        parts.append(f"<h2>{esc(s.title)}</h2>")
        if s.text:
            parts.append(f"<p class='caption'>{s.text}</p>")
        if s.figure is not None:
            data = base64.b64encode(Path(s.figure).read_bytes()).decode("ascii")
            parts.append(
                f'<img alt="{esc(s.figure.name)}" data-file="{esc(s.figure.name)}"'
                f' src="data:image/png;base64,{data}">'
            )
            parts.append(f"<p class='files'>figure: {esc(s.figure.name)}</p>")
        for caption, table, csv in s.tables:
            if not table.empty:
                if caption:
                    parts.append(f"<h3>{esc(caption)}</h3>")
                parts.append(table.to_html(index=False, escape=True, border=0))
            parts.append(f"<p class='files'>table: {esc(Path(csv).name)}</p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
