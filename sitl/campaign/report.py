"""``fcd campaign report DIR``: docs-ready Markdown and figures from a campaign's table.

Per scenario, controller and design: the success rate and the 5th, 50th and 95th
percentiles of settling time, overshoot, position error and recovery over the
successful runs.  Then LQI against H-infinity, paired on identical samples: for
each metric the Wilcoxon signed-rank test (:func:`scipy.stats.wilcoxon`) on the
samples both flew successfully, with the matched-pairs rank-biserial correlation
as effect size (``r = (R+ - R-) / (R+ + R-)`` over the ranks of the non-zero
differences LQI - H-infinity: +1 means LQI's figure is larger on every pair, and
as every figure here is better smaller, H-infinity better), and the samples on
which neither is stable.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from sitl.campaign.store import read_rows

__all__ = ["REPORTED_METRICS", "PairedComparison", "paired_comparison", "rank_biserial", "write_report"]

#: Figures reported, all better smaller: (column, label with unit).
REPORTED_METRICS = (("settling_s", "settling time [s]"), ("overshoot_pct", "overshoot [%]"),
                    ("position_error_mean_m", "mean position error [m]"), ("recovery_s", "recovery [s]"))
#: Significance level of the paired test.
ALPHA = 0.05


def rank_biserial(differences) -> float:
    """Matched-pairs rank-biserial correlation of paired differences (zeros dropped).

    Examples
    --------
    >>> rank_biserial([1.0, 2.0, 3.0])
    1.0
    >>> rank_biserial([1.0, -2.0, 3.0, -4.0])
    -0.2
    """
    from scipy.stats import rankdata

    d = np.asarray(differences, dtype=float)
    d = d[d != 0.0]
    if d.size == 0:
        return 0.0
    ranks = rankdata(np.abs(d))
    plus, minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((plus - minus) / (plus + minus))


@dataclass(frozen=True)
class PairedComparison:
    """LQI against H-infinity on one metric, over the samples both flew successfully."""

    scenario: str
    design: str
    metric: str
    pairs: int
    median_difference: float | None   # LQI - H-infinity, in the metric's unit
    p_value: float | None
    rank_biserial: float | None

    @property
    def verdict(self) -> str:
        """Which is better, in words."""
        if self.p_value is None:
            return "too few pairs to tell"
        if self.p_value >= ALPHA:
            return "no significant difference"
        return "H-infinity better" if (self.rank_biserial or 0.0) > 0 else "LQI better"


def _float(value: str) -> float | None:
    if value in ("", None):
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def paired_comparison(rows: list[dict], scenario: str, design: str, metric: str) -> PairedComparison:
    """Wilcoxon signed-rank test and rank-biserial effect of LQI - H-infinity on ``metric``."""
    from scipy.stats import wilcoxon

    by = {}
    for r in rows:
        if r["scenario"] == scenario and r["design"] == design and r["status"] == "ok":
            by[(r["controller"], r["sample"])] = _float(r.get(metric, ""))
    samples = sorted({s for (c, s) in by if c == "lqi"} & {s for (c, s) in by if c == "hinf"})
    d = np.array([by[("lqi", s)] - by[("hinf", s)] for s in samples
                  if by[("lqi", s)] is not None and by[("hinf", s)] is not None])
    if d.size < 6:
        return PairedComparison(scenario, design, metric, int(d.size),
                                float(np.median(d)) if d.size else None, None, None)
    if not np.any(d != 0.0):  # identical on every pair: no difference, and nothing for the test to rank
        return PairedComparison(scenario, design, metric, int(d.size), 0.0, 1.0, 0.0)
    p = float(wilcoxon(d).pvalue)
    return PairedComparison(scenario, design, metric, int(d.size), float(np.median(d)), p, rank_biserial(d))


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _plots(rows, groups, out_dir) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    labels = [f"{s}\n{c} {d}" for s, c, d in groups]
    fig, ax = plt.subplots(figsize=(max(4, 1.3 * len(groups)), 3.5))
    rates = [100 * np.mean([r["status"] == "ok" for r in rows if (r["scenario"], r["controller"], r["design"]) == g])
             for g in groups]
    ax.bar(range(len(groups)), rates, color="tab:blue")
    ax.set_xticks(range(len(groups)), labels, fontsize=7)
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 105)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "success_rate.png"), dpi=90)
    plt.close(fig)
    names.append("success_rate.png")
    for metric, label in REPORTED_METRICS:
        data = [[v for r in rows if (r["scenario"], r["controller"], r["design"]) == g and r["status"] == "ok"
                 and (v := _float(r.get(metric, ""))) is not None] for g in groups]
        if not any(data):
            continue
        fig, ax = plt.subplots(figsize=(max(4, 1.3 * len(groups)), 3.5))
        ax.boxplot([d if d else [np.nan] for d in data], whis=(5, 95))
        ax.set_xticks(range(1, len(groups) + 1), labels, fontsize=7)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, f"{metric}.png"), dpi=90)
        plt.close(fig)
        names.append(f"{metric}.png")
    return names


def write_report(out_dir: str) -> str:
    """Write ``report.md`` and its figures into ``out_dir``; return the report's path."""
    meta_path = os.path.join(out_dir, "campaign.json")
    if not os.path.exists(meta_path):
        raise ValueError(f"{out_dir} holds no campaign (no campaign.json)")
    with open(meta_path) as handle:
        meta = json.load(handle)
    rows = read_rows(os.path.join(out_dir, meta["table"]))
    if not rows:
        raise ValueError(f"{out_dir}: the campaign's table has no rows yet")
    groups = sorted({(r["scenario"], r["controller"], r["design"]) for r in rows})
    lines = [f"# Robustness campaign `{meta['name']}`", "",
             f"{len(rows)} runs: {meta.get('samples')} samples ({meta.get('sampling')} sampling, seed "
             f"{meta.get('seed')}) of each of scenarios {', '.join(meta.get('scenarios', []))}, controllers "
             f"{', '.join(meta.get('controllers', []))}, designs {', '.join(meta.get('designs', []))}"
             + (f", each flown for its first {meta['duration_s']:g} s" if meta.get("duration_s") else "") + ".",
             "The controller is designed for the thesis's nominal vehicle; the plant flies the sampled one.", "",
             "Uncertainty (uniform on each interval): "
             + ", ".join(f"{k} in [{v[0]:.4g}, {v[1]:.4g}]" for k, v in meta.get("uncertainty", {}).items())
             + "".join(f"; {k} {v[0]:.4g}..{v[1]:.4g} per motor" if isinstance(v, list) else f"; {k} {v:g}"
                       for k, v in meta.get("per_part", {}).items())
             + f"; noise profiles {', '.join(meta.get('noise_profiles', []))}"
             + ("" if meta.get("sensor_biases", True) else ", without turn-on biases") + ".", "",
             "## Success rate and percentiles (successful runs; p5 / p50 / p95)", "",
             "Settled: the share of successful runs whose every step entered and stayed in its 2 % band "
             "(settling time is over those).", "",
             "| scenario | controller | design | runs | success | settled | "
             + " | ".join(label for _, label in REPORTED_METRICS) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(REPORTED_METRICS)]
    for g in groups:
        mine = [r for r in rows if (r["scenario"], r["controller"], r["design"]) == g]
        ok = [r for r in mine if r["status"] == "ok"]
        cells = []
        for metric, _ in REPORTED_METRICS:
            values = [v for r in ok if (v := _float(r.get(metric, ""))) is not None]
            cells.append(" / ".join(_fmt(float(np.percentile(values, q))) for q in (5, 50, 95)) if values else "-")
        judged = [r for r in ok if r.get("settled") in ("True", "False")]
        settled = f"{100 * sum(r['settled'] == 'True' for r in judged) / len(judged):.0f} %" if judged else "-"
        lines.append(f"| {g[0]} | {g[1]} | {g[2]} | {len(mine)} | {100 * len(ok) / len(mine):.0f} % | {settled} | "
                     + " | ".join(cells) + " |")
    reasons: dict[str, int] = {}
    for r in rows:
        if r["status"] == "failed":
            reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
    if reasons:
        lines += ["", "Failure reasons: " + "; ".join(f"{n} x {why}" for why, n in sorted(reasons.items()))]
    lines += ["", "## LQI against H-infinity on identical samples", "",
              "Wilcoxon signed-rank test on LQI - H-infinity over the samples both flew successfully; effect: "
              "matched-pairs rank-biserial r (+1: LQI larger on every pair, so H-infinity better, every figure "
              f"being better smaller); significant at p < {ALPHA}.", "",
              "| scenario | design | figure | pairs | median LQI - H-inf | p | r | verdict |",
              "|---|---|---|---|---|---|---|---|"]
    stability = []
    for scenario in sorted({g[0] for g in groups}):
        for design in sorted({g[2] for g in groups if g[0] == scenario}):
            flown = {g[1] for g in groups if g[0] == scenario and g[2] == design}
            if not {"lqi", "hinf"} <= flown:
                continue
            for metric, label in REPORTED_METRICS:
                c = paired_comparison(rows, scenario, design, metric)
                if c.pairs == 0:
                    continue
                lines.append(f"| {scenario} | {design} | {label} | {c.pairs} | {_fmt(c.median_difference)} | "
                             f"{_fmt(c.p_value, 2)} | {_fmt(c.rank_biserial, 2)} | {c.verdict} |")
            status = {(r["controller"], r["sample"]): r["status"] for r in rows
                      if r["scenario"] == scenario and r["design"] == design}
            samples = sorted({s for (_, s) in status}, key=int)
            both_ok = sum(status.get(("lqi", s)) == status.get(("hinf", s)) == "ok" for s in samples)
            neither = [s for s in samples if status.get(("lqi", s)) == status.get(("hinf", s)) == "failed"]
            only_lqi = sum(status.get(("lqi", s)) == "ok" and status.get(("hinf", s)) == "failed" for s in samples)
            only_hinf = sum(status.get(("hinf", s)) == "ok" and status.get(("lqi", s)) == "failed" for s in samples)
            stability.append(f"- {scenario}, {design}: both stable on {both_ok} of {len(samples)} samples, only LQI "
                             f"on {only_lqi}, only H-infinity on {only_hinf}, neither on {len(neither)}"
                             + (f" (samples {', '.join(neither[:20])}{' ...' if len(neither) > 20 else ''})"
                                if neither else "") + ".")
    lines += ["", "## Where each is stable", ""] + (stability or ["- no scenario was flown by both controllers."])
    figures = _plots(rows, groups, out_dir)
    lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    path = os.path.join(out_dir, "report.md")
    with open(path, "w") as handle:
        handle.write("\n".join(lines) + "\n")
    return path
