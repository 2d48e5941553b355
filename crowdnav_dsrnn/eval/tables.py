"""The report's markdown tables, and the cells of a markdown table.

Every table is a pure function of the loaded results (:data:`~crowdnav_dsrnn.eval.registry.Results`)
and the shipped-model records (:class:`~crowdnav_dsrnn.eval.shipping.ShippedModel`): Table I,
the outcome rates, the shipped models and the goal / findings check. A method without a result is
shown as "not yet", never with invented numbers. :func:`lost_cells` reads tables back, to tell
which measured cells a new version of a file would lose.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from crowdnav_dsrnn.eval.deploy import HOLONOMIC_MODELS
from crowdnav_dsrnn.eval.registry import (
    EXPERIMENT_LABELS, GROUP_EXPERIMENTS, HEADROOM_MODEL_FILES, METHOD_LABELS, METHODS, PAPER_NAV_TIME,
    REAL_CROWD_MODEL_FILES, SEEN_DEPLOYMENT_MODEL_FILES, SEEN_MODEL_FILES, VALUE_BASELINES, Results,
    replaced_result_path,
)
from crowdnav_dsrnn.paths import EXPERIMENTS

if TYPE_CHECKING:
    from crowdnav_dsrnn.eval.shipping import ShippedModel

GOAL_SUCCESS, GOAL_COLLISION = 0.95, 0.03
"""The goal for DS-RNN in every experiment: success at least, collision at most (navigation time at
or below the paper's)."""


def _fmt(value, digits=2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def table1_markdown(results: Results) -> str:
    """Table I: navigation time (s), ours with the paper's in parentheses; 'not yet' without results."""
    header = "| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in EXPERIMENTS) + " |"
    lines = [header, "|" + "---|" * (len(EXPERIMENTS) + 1)]
    for method in METHODS:
        cells = []
        for k, e in enumerate(EXPERIMENTS):
            r = results.get((method, e))
            paper = PAPER_NAV_TIME[method][k]
            cells.append(f"{_fmt(r['nav_time_s'])} ({paper:.2f})" if r else f"not yet ({paper:.2f})")
        lines.append(f"| {METHOD_LABELS[method]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def outcomes_markdown(results: Results) -> str:
    """Success / collision / timeout rates per method and experiment."""
    lines = ["| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in EXPERIMENTS) + " |",
             "|" + "---|" * (len(EXPERIMENTS) + 1)]
    for method in METHODS:
        cells = []
        for e in EXPERIMENTS:
            r = results.get((method, e))
            cells.append(f"{r['success_rate']:.2f} / {r['collision_rate']:.2f} / {r['timeout_rate']:.2f}"
                         if r else "not yet")
        lines.append(f"| {METHOD_LABELS[method]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def models_markdown(models: list[ShippedModel], results: Results, link_prefix: str = "../") -> str:
    """The shipped models: network, training, the checkpoint picked, and its test results.

    ``link_prefix`` leads from the file the table goes into to the repository root."""
    if not models:
        return "No trained model shipped yet."
    lines = ["| model | network | trained on | checkpoint (by validation success) | test cases: success / collision / "
             "timeout, nav time |", "|---|---|---|---|---|"]
    for m in models:
        val = m.validation
        picked = f"{m.global_step / 1e6:.2f}M env steps"
        if val:
            picked += (f", validation {val['success_rate']:.2f} / {val['collision_rate']:.2f} / "
                       f"{val['timeout_rate']:.2f}, after {val['wall_time_s'] / 3600:.1f} h")
        sel = m.selection
        if sel:
            r = next(c["revalidation"] for c in sel["candidates"] if c["global_step"] == sel["picked_global_step"])
            picked += (f"; re-validation {r['success_rate']:.3f} / {r['collision_rate']:.3f} / "
                       f"{r['timeout_rate']:.3f} ({sel['episodes']} episodes, seeds {sel['seeds'][0]}.."
                       f"{sel['seeds'][1]}, best of {len(sel['candidates'])} checkpoints, "
                       f"[selection]({link_prefix}models/{m.stem}_selection.json))")
        if m.progress is not None:
            picked += (f"; [curve]({link_prefix}models/{m.stem}_curve.png), "
                       f"[CSV]({link_prefix}models/{m.stem}_progress.csv)")
        tests = []
        for e in m.experiments:
            r = results.get((m.kind, e))
            tests.append(f"{EXPERIMENT_LABELS[e]}: " + (
                f"{r['success_rate']:.3f} / {r['collision_rate']:.3f} / {r['timeout_rate']:.3f}, "
                f"{_fmt(r['nav_time_s'])} s" if r else "not evaluated yet"))
        fine_tunes = [(f, grid) for f in models if f.init_from == m.file and (grid := _grid_experiments(f, models))]
        for f, grid in fine_tunes:
            tests.append(("" if not m.experiments else f"{', '.join(EXPERIMENT_LABELS[e] for e in grid)}: ")
                         + f"replaced in the grid by its fine-tune `models/{f.file}`; its own test results: " + ", ".join(
                f"[{EXPERIMENT_LABELS[e]}]({link_prefix}{replaced_result_path(Path('results'), m.file, m.kind, e).as_posix()})"
                for e in grid))
        if m.file in SEEN_MODEL_FILES:
            tests.append(f"[humans who see the robot]({link_prefix}results/README.md#humans-who-see-the-robot)")
            if m.file in SEEN_DEPLOYMENT_MODEL_FILES:
                tests.append(f"[deployment among attentive humans]({link_prefix}results/README.md"
                             "#among-attentive-humans)")
        elif m.file in HEADROOM_MODEL_FILES:
            tests.append(f"[speed headroom table]({link_prefix}results/README.md"
                         "#speed-headroom-the-same-cases-on-a-faster-robot)")
        elif m.training_scenes or m.file in REAL_CROWD_MODEL_FILES:
            tests.append(f"[real crowds table]({link_prefix}results/README.md#real-crowds-ethucy)")
        elif not m.experiments and (not fine_tunes or m.stem in HOLONOMIC_MODELS):
            tests.append(f"[deployment table]({link_prefix}results/README.md"
                         "#deployment-the-turtlebot-experiment-three-ways-of-sensing)")
        lines.append(f"| `models/{m.file}` | {METHOD_LABELS[m.kind]} ({m.parameters:,} parameters) | "
                     f"{m.training} | {picked} | {'<br>'.join(tests)} |")
    return "\n".join(lines)


def _grid_experiments(model: ShippedModel, models: list[ShippedModel]) -> tuple[str, ...]:
    """The experiments that ``model`` or a fine-tune of it (at any remove) plays in the grid."""
    found = set(model.experiments)
    for f in models:
        if f.init_from == model.file and f is not model:
            found |= set(_grid_experiments(f, models))
    return tuple(e for e in EXPERIMENTS if e in found)


def findings_markdown(results: Results) -> str:
    """The goal and the paper's qualitative findings, checked on the results."""
    lines = [f"DS-RNN goal: success >= {GOAL_SUCCESS:.2f}, collision <= {GOAL_COLLISION:.2f}, navigation time "
             "at or below the paper's.", "",
             "| experiment | success | collision | nav time (paper) | goal met |", "|---|---|---|---|---|"]
    for k, e in enumerate(EXPERIMENTS):
        r = results.get(("dsrnn", e))
        if r is None:
            lines.append(f"| {EXPERIMENT_LABELS[e]} | not yet | | | |")
            continue
        paper = PAPER_NAV_TIME["dsrnn"][k]
        checks = {"success": r["success_rate"] >= GOAL_SUCCESS, "collision": r["collision_rate"] <= GOAL_COLLISION,
                  "nav time": r["nav_time_s"] is not None and not math.isnan(r["nav_time_s"])
                  and r["nav_time_s"] <= paper}
        met = "yes" if all(checks.values()) else "no (" + ", ".join(k2 for k2, ok in checks.items() if not ok) + ")"
        lines.append(f"| {EXPERIMENT_LABELS[e]} | {r['success_rate']:.3f} | {r['collision_rate']:.3f} | "
                     f"{_fmt(r['nav_time_s'])} ({paper:.2f}) | {met} |")
    lines += ["", "The paper's qualitative findings:", ""]
    for method in ("orca", "sf"):
        rates = [results.get((method, e)) for e in GROUP_EXPERIMENTS]
        if all(rates):
            t = [r["timeout_rate"] for r in rates]
            verdict = "holds" if t[0] < t[1] < t[2] else "does not hold"
            lines.append(f"- {METHOD_LABELS[method]} times out (freezes) more as the Group env gets denser: "
                         f"{verdict} (timeout {t[0]:.2f} / {t[1]:.2f} / {t[2]:.2f} at 10 / 15 / 20 humans).")
    pairs = [(e, results[("rnn_attn", e)], results[("dsrnn", e)]) for e in EXPERIMENTS
             if ("rnn_attn", e) in results and ("dsrnn", e) in results]
    if pairs:
        below = [e for e, a, d in pairs if a["success_rate"] < d["success_rate"]]
        detail = ", ".join(f"{EXPERIMENT_LABELS[e]} {a['success_rate']:.2f} vs {d['success_rate']:.2f}"
                           for e, a, d in pairs)
        lines.append(f"- RNN+Attn below DS-RNN (success): {len(below)} of {len(pairs)} experiments ({detail}).")
    else:
        lines.append("- RNN+Attn below DS-RNN: not yet (needs both models on the same experiment).")
    lines += _value_baseline_findings(results)
    return "\n".join(lines)


def _value_baseline_findings(results: Results) -> list[str]:
    """The paper's claims on CADRL, OM-SARL and RGL: below DS-RNN, and large timeouts in the Group env."""
    pairs = [(m, e) for m in VALUE_BASELINES for e in EXPERIMENTS if (m, e) in results and ("dsrnn", e) in results]
    if not pairs:
        return ["- CADRL, OM-SARL and RGL below DS-RNN: not yet (needs a baseline and DS-RNN on the same experiment)."]
    above = [(m, e) for m, e in pairs if results[(m, e)]["success_rate"] >= results[("dsrnn", e)]["success_rate"]]
    detail = ", ".join(f"{METHOD_LABELS[m]} {EXPERIMENT_LABELS[e]} {results[(m, e)]['success_rate']:.2f} vs "
                       f"{results[('dsrnn', e)]['success_rate']:.2f}" for m, e in above)
    lines = [f"- CADRL, OM-SARL and RGL below DS-RNN (success): {len(pairs) - len(above)} of {len(pairs)} "
             f"(method, experiment) pairs" + (f"; at or above it: {detail}." if above else ".")]
    group = [(m, e) for m, e in pairs if e in GROUP_EXPERIMENTS]
    if group:
        more = [(m, e) for m, e in group if results[(m, e)]["timeout_rate"] > results[("dsrnn", e)]["timeout_rate"]]
        detail = "; ".join(f"{METHOD_LABELS[m]} " + " / ".join(f"{results[(m, e)]['timeout_rate']:.3f}"
                                                            for e in GROUP_EXPERIMENTS if (m, e) in results)
                           for m in VALUE_BASELINES if any(pm == m for pm, _ in group))
        dsrnn = " / ".join(f"{results[('dsrnn', e)]['timeout_rate']:.3f}" for e in GROUP_EXPERIMENTS
                           if ("dsrnn", e) in results)
        lines.append(f"- The Deep V-Learning baselines time out more than DS-RNN in the Group env (the paper: "
                     f"\"large timeout rates\"): {len(more)} of {len(group)} (method, density) pairs (timeout at "
                     f"10 / 15 / 20 humans: {detail}; DS-RNN {dsrnn}).")
    return lines


def _caption(line: str) -> str | None:
    """What names the tables after ``line``: a heading's text, or a paragraph's leading **bold**
    span (the numbers that follow it change with the results, the name does not)."""
    if line.startswith("#"):
        return line.lstrip("#").strip()
    if line.startswith("**") and "**" in line[2:]:
        return line[2:line.index("**", 2)]
    return None


def _row_labels(rows: list[tuple]) -> list[str]:
    """A label per body row: its first cell, with the second cell's name (before any " (") where
    the first repeats in the table (a failure table's outcome / class rows), numbered where even
    that repeats."""
    firsts = [r[0] for r in rows]
    names = [r[0] if firsts.count(r[0]) == 1 or len(r) < 2 else f"{r[0]} / {r[1].split(' (')[0]}" for r in rows]
    seen: dict[str, int] = {}
    labels = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        labels.append(name if names.count(name) == 1 else f"{name} #{seen[name]}")
    return labels


def table_cells(text: str) -> dict[tuple, str]:
    """Every body cell of the markdown tables in ``text``, keyed by (the table's caption: the last
    heading or bold-led paragraph above it, the header's first cell, occurrence of such tables under
    that caption, row label, column label). A table that gains a column (a new method) keeps the
    keys of its other cells, and tables added under other captions shift no keys."""
    cells: dict[tuple, str] = {}
    seen: dict[tuple, int] = {}
    caption = ""
    tables: list[tuple[tuple, tuple, list[tuple]]] = []  # (table key, header, body rows)
    in_table = False
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("|"):
            caption = _caption(line) or caption
            in_table = False
            continue
        row = tuple(c.strip() for c in line.strip("|").split("|"))
        if not in_table:
            in_table = True
            seen[(caption, row[0])] = seen.get((caption, row[0]), 0) + 1
            tables.append(((caption, row[0], seen[(caption, row[0])]), row, []))
        elif not all(set(c) <= set("-: ") for c in row):
            tables[-1][2].append(row)
    for key, header, rows in tables:
        for label, row in zip(_row_labels(rows), rows):
            for col, cell in zip(header[1:], row[1:]):
                cells[key + (label, col)] = cell
    return cells


def _absent(cell: str) -> int:
    return cell.count("not yet") + cell.count("not evaluated yet")


def lost_cells(old: str, new: str) -> list[str]:
    """'row / column' of every table cell of ``old`` that holds a measurement and that ``new`` drops
    or turns into "not yet" (the cells of a table that ``new`` has no longer count too)."""
    before, after = table_cells(old), table_cells(new)
    lost = []
    for key, cell in before.items():
        if cell in ("", "–", "not yet", "not evaluated yet"):  # nothing measured there to lose
            continue
        if key not in after or _absent(after[key]) > _absent(cell):
            lost.append(f"{key[3]} / {key[4]}")
    return lost
