"""Fig. 1: the silo, drawn from the study's own scene, and the workflow of the study."""

from __future__ import annotations

import math

from clog.pipeline import figures
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import Section, caption, fig_ref, page_size, save_fig


def _scene(data: ReportData):
    """The DEM scene to draw: the study's (its refine's silo and DEM fields), at the DEM's D50
    of the representative friction rounded to 1/4 d; the reference scene with the screen's
    grain count where the study has no refine."""
    from clog.dem import Scene

    row = data.row("dem", data.rep_mu) if data.rep_mu is not None else None
    D = round(float(row["D50"]) * 4) / 4 if row and math.isfinite(row["D50"]) else 4.0
    if data.scene is not None:
        import dataclasses

        return dataclasses.replace(data.scene, D=D, mu=data.rep_mu or 0.5)
    n = int(data.ca["n_grains"].iloc[0]) if "n_grains" in data.ca else 200
    return Scene(D=D, mu=data.rep_mu or 0.5, n_grains=n)


def stages_run(data: ReportData) -> dict:
    """Which stages the study has run (for the workflow's boxes)."""
    r = data.results
    return {"screen": r.screen is not None, "refine": r.refine is not None,
            "calibrate": r.calibration is not None, "calibrated": r.calibrated is not None,
            "report": True}  # fmt: skip


def silo(data: ReportData) -> Section:
    sc = _scene(data)
    fig, (top, bottom) = figures.plt.subplots(
        2,
        1,
        figsize=page_size(10, 7.4),
        layout="constrained",
        gridspec_kw={"height_ratios": [3.2, 1]},
    )
    figures.silo_scene(sc, ax=top)
    figures.workflow(ax=bottom, stages=stages_run(data))
    path = save_fig(fig, data.out / "silo.png")
    ran = stages_run(data)
    text = caption(
        "silo", D=f"{sc.D:g}", angle=f"{sc.wall_angle_deg:g}", height=f"{sc.wall_height:g}",
        n=sc.n_grains, mu=f"{sc.mu:g}", from_refine=data.scene is not None,
        missing=[k for k, v in ran.items() if not v],
    )  # fmt: skip
    return Section(f"The silo and the workflow ({fig_ref(1)})", "silo", text, path)
