"""Intermittent flow (``clog avalanche``): avalanche sizes, clog durations and flow rate in a
recirculating silo, both models side by side."""

from __future__ import annotations

import pandas as pd

from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    MODEL_NAMES,
    Section,
    no_data,
    panels,
    save_fig,
    table,
)
from clog.pipeline.store import write_atomic


def _flow_names() -> dict:
    """Each recirculating model of a study and its model's name in the report (CA, DEM)."""
    from clog.pipeline.avalanche import FLOW_MODELS

    return {flow: MODEL_NAMES[m] for m, flow in FLOW_MODELS.items()}


def avalanches(data: ReportData) -> list[Section]:
    """The intermittent-flow section (empty list when the study has no recirculating runs):
    both models side by side, <s>(D) against D^2, size distributions, arrest-time survival,
    alpha against sigma and D, W(D) with the Beverloo fit, and the summary table."""
    from clog.pipeline import avalanche as avm
    from clog.pipeline import avalanche_figures as af

    out = data.out
    names = _flow_names()
    tabs = {}
    for res in data.avalanches:
        fm = avm.FLOW_MODELS[res.spec["model"]]
        if res.avalanches is not None and len(res.avalanches):
            tabs[fm] = (res.avalanches, res.summary)
    if not tabs:
        return []
    summary = pd.concat([t[1] for t in tabs.values()], ignore_index=True)
    csv = out / "avalanche_summary.csv"
    write_atomic(csv, lambda p: summary.to_csv(p, index=False))
    unit = avm.TIME_UNIT

    def side_by_side(name, draw):
        fig, axes = panels(2)
        for ax, fm in zip(axes, names, strict=True):
            if fm in tabs:
                draw(fm, *tabs[fm], ax)
            else:
                no_data(ax, f"no {names[fm]} avalanche runs in this study")
            ax.set_title(f"{names[fm]}: {ax.get_title()}" if ax.get_title() else names[fm])
        return save_fig(fig, out / f"{name}.png")

    first = side_by_side("avalanche_size_vs_D2", lambda fm, av, sm, ax: af.size_vs_D2(sm, ax=ax))
    more = [
        ("Avalanche size distributions P(S >= s) with exponential tail fits (dashed).",
         side_by_side("avalanche_sizes", lambda fm, av, sm, ax: af.size_distribution(av, ax=ax))),
        ("Arrest-time survival (Kaplan-Meier; censored: clogs unbroken at the end of a run);"
         " a power-law tail t^(1 - alpha) is straight on these axes.",
         side_by_side("arrest_survival",
                lambda fm, av, sm, ax: af.arrest_survival(av, unit[fm], ax=ax))),
        ("Tail exponent alpha against the agitation sigma; alpha <= 2 (dotted) is the clogged"
         " regime, where the mean arrest time diverges (Zuriguel et al., Sci. Rep. 4, 7324,"
         " 2014).",
         side_by_side("alpha_vs_sigma", lambda fm, av, sm, ax: af.alpha_vs(sm, "sigma", ax=ax))),
        ("Tail exponent alpha against D.",
         side_by_side("alpha_vs_D", lambda fm, av, sm, ax: af.alpha_vs(sm, "D", ax=ax))),
        ("Flow rate W(D) at constant head from the steady window (first 10 % of each run and"
         " all arrests left out), with the Beverloo fit W = C (D - k)^b.",
         side_by_side("flow_rate_vs_D",
                lambda fm, av, sm, ax: af.flow_rate_vs_D(sm, unit[fm], ax=ax))),
    ]  # fmt: skip
    cols = ["model", "D", "mu", "sigma", "tap", "n_avalanches", "n_first_discarded",
            "mean_size", "mean_size_low", "mean_size_high", "alpha", "alpha_low", "alpha_high",
            "alpha_gof_p", "alpha_note", "clogged", "flow_rate", "flow_rate_low",
            "flow_rate_high", "time_unit"]  # fmt: skip
    n_runs = sum(t[0].groupby(["point_id", "realization"]).ngroups for t in tabs.values())
    text = [
        "Recirculating silo (grains that leave are put back above the pile, so the head stays"
        f" steady): {n_runs} runs. An avalanche ends at a time between exits longer than the"
        " run's gap; the first avalanche of every run starts from the settled pile and is"
        " discarded (n_first_discarded), as is a last one cut by the end of a run.",
        "Intervals are 95 %: <s> exact for geometric sizes, alpha from the censored power-law"
        " likelihood (t_min by the Clauset-Shalizi-Newman scan, which costs some coverage:"
        " docs/avalanches.md), W by batch means. alpha and the clogged verdict are given only"
        " where the arrests have a tail to fit and the power law passes Clauset's"
        " goodness-of-fit test (alpha_gof_p >= 0.1); alpha_note says why a point has none. CA"
        " times are in lattice steps, DEM times in tau = sqrt(d/g).",
    ]
    shown = summary[[c for c in cols if c in summary]]
    return [
        Section(
            "Intermittent flow: avalanches, clogs and flow rate",
            "avalanches",
            text,
            first,
            [table("Per point (avalanche_summary.csv)", shown, csv)],
            more,
        )  # fmt: skip
    ]
