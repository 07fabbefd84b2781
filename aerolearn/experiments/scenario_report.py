"""Tables and the summary figure of a scenario suite, from its stored episodes.

Per scenario and controller, over every stored seed (``DIR/scenarios/seed_XXX/NAME.json``):

* success — episodes that touched down on the pad within 15 cm of its centre, of all
  episodes; ``± seeds``: the sample s.d. across seeds of the per-seed success rate;
* μ / σ r — mean and sample s.d. of the landing error over the episodes that touched down
  on the pad, pooled over seeds; ``± seeds``: the s.d. across seeds of the per-seed μr;
* touchdown — mean touchdown speed over the same on-pad landings;
* asked — share of the policy's episodes in which the cue rule would have asked for an
  intervention (``—`` for the baselines, which have no uncertainty);
* stale — share of ticks held because the camera's newest frame was too old;
* endings — episodes per ending (touchdown, timeout, crash, geofence, pad_side_collision).

Written into ``DIR/scenarios/``: ``NAME.md`` and ``NAME.json`` per scenario, ``summary.md`` /
``summary.json`` (every scenario's table in suite order) and ``scenarios.png`` (success
rate and μr per scenario and controller).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from aerolearn.experiments.plots import COLOURS, _note, _save
from aerolearn.experiments.results import mean, std
from aerolearn.experiments.scenarios import LABELS, Suite

COLOUR = {"demo": COLOURS["Rollout"], "rai": COLOURS["R.A.I."], "pid": COLOURS["PID"],
          "lqr": COLOURS["LQR"], "mrac": COLOURS["MRAC"]}


def load_episodes(out: Path, scenario: str) -> list[dict[str, Any]]:
    """Every stored episode of ``scenario``, all seeds, in seed order."""
    rows: list[dict[str, Any]] = []
    for path in sorted((out / "scenarios").glob(f"seed_*/{scenario}.json")):
        rows += json.loads(path.read_text())["episodes"]
    return rows


def controller_row(eps: Sequence[dict[str, Any]], controller: str) -> dict[str, Any]:
    """The table row of one controller (see the module docstring)."""
    mine = [e for e in eps if e["controller"] == controller]
    seeds = sorted({e["seed"] for e in mine})
    pad = [e for e in mine if e["on_pad"]]
    per_seed = {s: [e for e in mine if e["seed"] == s] for s in seeds}
    rate = [sum(e["success"] for e in v) / len(v) for v in per_seed.values()]
    mur = [mean([e["r_cm"] for e in v if e["on_pad"]]) for v in per_seed.values()]
    asks = [e["asked"] for e in mine if e["asked"] is not None]
    n = len(mine)
    return {
        "controller": controller, "label": LABELS[controller], "seeds": len(seeds),
        "episodes": n, "success": sum(e["success"] for e in mine),
        "success_rate": sum(e["success"] for e in mine) / n if n else math.nan,
        "success_rate_sd_seeds": std(rate) if len(rate) > 1 else math.nan,
        "on_pad": len(pad), "mean_r_cm": mean([e["r_cm"] for e in pad]),
        "std_r_cm": std([e["r_cm"] for e in pad]),
        "mean_r_cm_sd_seeds": std(mur) if len(mur) > 1 else math.nan,
        "touchdown_mps": mean([e["touchdown_mps"] for e in pad]),
        "asked": sum(asks) if asks else None,
        "asked_rate": sum(asks) / len(asks) if asks else math.nan,
        "stale_share": mean([e["stale_share"] for e in mine]),
        "endings": {k: sum(e["reason"] == k for e in mine)
                    for k in sorted({e["reason"] for e in mine})},
    }


def _f(v: float | None, nd: int = 1) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def _pct(v: float) -> str:
    return "—" if math.isnan(v) else f"{100 * v:.0f} %"


HEADER = ("| controller | seeds | episodes | success (≤ 15 cm) | ± seeds | on pad | "
          "μ / σ r (cm) | μr ± seeds | touchdown (m/s) | asked | stale | endings |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def markdown_row(r: dict[str, Any]) -> str:
    asked = "—" if r["asked"] is None else f"{r['asked']}/{r['episodes']}"
    return (f"| {r['label']} | {r['seeds']} | {r['episodes']} | {r['success']}/{r['episodes']}"
            f" ({_pct(r['success_rate'])}) | {_pct(r['success_rate_sd_seeds'])} | "
            f"{r['on_pad']} | {_f(r['mean_r_cm'])} / {_f(r['std_r_cm'])} | "
            f"{_f(r['mean_r_cm_sd_seeds'])} | {_f(r['touchdown_mps'], 2)} | {asked} | "
            f"{_pct(r['stale_share'])} | "
            + ", ".join(f"{k} {v}" for k, v in r["endings"].items()) + " |")


def scenario_table(out: Path, suite: Suite, name: str) -> dict[str, Any]:
    sc = next(s for s in suite.scenarios if s.name == name)
    eps = load_episodes(out, name)
    rows = [controller_row(eps, c) for c in suite.settings.controllers
            if any(e["controller"] == c for e in eps)]
    return {"scenario": name, "description": sc.description, "overrides": sc.overrides,
            "rows": rows}


def _markdown(t: dict[str, Any]) -> str:
    over = json.dumps(t["overrides"], default=str)
    return "\n".join([f"### {t['scenario']}", "", t["description"] or "", "",
                      f"overrides: `{over}`", "", HEADER,
                      *(markdown_row(r) for r in t["rows"]), ""])


def write_report(out: Path, suite: Suite) -> list[dict[str, Any]]:
    """Every table (md + json) and the figure; returns the tables."""
    folder = out / "scenarios"
    tables = [scenario_table(out, suite, sc.name) for sc in suite.scenarios]
    for t in tables:
        (folder / f"{t['scenario']}.md").write_text(_markdown(t))
        (folder / f"{t['scenario']}.json").write_text(json.dumps(t, indent=1, default=str))
    head = [f"# Scenario suite `{suite.name}`", "", suite.settings.description, "",
            "success: on the pad within 15 cm, of all episodes; μ/σ r over on-pad landings; "
            "± seeds: s.d. across seeds; asked: episodes where the cue rule would have asked; "
            "stale: ticks held on an old camera frame.", ""]
    (folder / "summary.md").write_text("\n".join(head + [_markdown(t) for t in tables]))
    (folder / "summary.json").write_text(json.dumps({"suite": suite.name, "tables": tables},
                                                    indent=1, default=str))
    _save(summary_figure(tables), folder / "scenarios.png")
    return tables


def summary_figure(tables: Sequence[dict[str, Any]]) -> Figure:
    """Success rate and μr per scenario (rows of bars: one per controller)."""
    names = [t["scenario"] for t in tables]
    ctrls = list(dict.fromkeys(r["controller"] for t in tables for r in t["rows"]))
    fig = Figure(figsize=(min(14.0, max(8.0, 0.35 * len(names) * max(1, len(ctrls)))), 7.5),
                 layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(names))
    w = 0.8 / max(1, len(ctrls))
    for j, c in enumerate(ctrls):
        rows = [next((r for r in t["rows"] if r["controller"] == c), None) for t in tables]

        def get(k: str, rows: list[dict[str, Any] | None] = rows) -> np.ndarray:
            return np.array([math.nan if r is None else r[k] for r in rows], float)

        sd = np.nan_to_num(get("success_rate_sd_seeds"))
        xs = x + (j - (len(ctrls) - 1) / 2) * w
        ax1.bar(xs, 100 * get("success_rate"), w, yerr=100 * sd, color=COLOUR[c],
                label=LABELS[c], capsize=2)
        for xi, r in zip(xs, rows, strict=True):
            if r is not None:
                ax1.text(xi, 1.0, f"{r['success']}/{r['episodes']}", rotation=90, ha="center",
                         va="bottom", fontsize=6, color="0.2")
        ax2.bar(xs, get("mean_r_cm"), w, yerr=np.nan_to_num(get("mean_r_cm_sd_seeds")),
                color=COLOUR[c], capsize=2)
    ax1.set(ylabel="on the pad within 15 cm (%)", ylim=(0, 105),
            title="Scenario suite: success and landing error per controller")
    ax2.axhline(15.0, color="0.4", ls="--", lw=1)
    ax2.set(ylabel="μr over on-pad landings (cm; none: no bar)", yscale="log")
    ax2.set_xticks(x, names, rotation=30, ha="right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, axis="y")
    fig.legend(*ax1.get_legend_handles_labels(), ncols=min(5, len(ctrls)), fontsize=8,
               loc="outside lower center")
    if not names:
        _note(ax1, "no scenarios stored")
    return fig
