"""The README's results table, generated from a report's JSON (never typed by hand).

The table sits between :data:`START` and :data:`END` in README.md; :func:`update_readme` rewrites
only that block (and appends it, with a heading, when the README has none yet).
"""

from __future__ import annotations

import json
from pathlib import Path

from learn2drive.errors import DataFormatError
from learn2drive.report.html import difference, fmt
from learn2drive.report.runner import write_text_atomic

START = "<!-- results:start -->"
END = "<!-- results:end -->"


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def results_table(report: dict) -> str:
    """Markdown: one row per thesis number with ours beside it, and the data each side used; then the
    experiments that were not produced, with the reason."""
    lines = [
        f"Generated from `{_cell(report.get('command') or 'learn2drive reproduce')}` "
        f"({report['generated_utc']}, data: {_cell(report['data_root'] or 'simulator only')}, seed "
        f"{report['seed']}{', quick settings' if report['quick'] else ''}"
        f"{'; AN UNFINISHED RUN' if not report.get('complete', True) else ''}). Regenerate with "
        "`learn2drive reproduce --data DIR --out DIR --update-readme README.md`.",
        "",
        "| experiment | thesis | quantity | thesis value | learn2drive | difference | thesis data | our data |",
        "|---|---|---|---|---|---|---|---|",
    ]
    missing = []
    for e in report["experiments"]:
        r = e["result"]
        if r is None:
            missing.append(e)
            continue
        ours_data = "; ".join(r["outcome"]["data"]) or "simulator"
        if e.get("reason"):  # a result kept from a run with other parameters or code
            ours_data += f" ({e['reason']})"
        metrics = r["outcome"]["metrics"]
        for key, ref in r["references"].items():
            ours = metrics.get(key)
            d, rel = difference(ours, ref["value"])
            lines.append("| " + " | ".join(_cell(c) for c in (
                e["name"], ref["where"], f"{ref['label']} ({ref['unit']})" if ref["unit"] else ref["label"],
                fmt(ref["value"]), fmt(ours), d if rel == "-" else f"{d} ({rel})", e.get("thesis_data", ""),
                ours_data)) + " |")
        if not r["references"]:
            lines.append("| " + " | ".join(_cell(c) for c in (
                e["name"], e["thesis"], "(figure only)", "-", "-", "-", e.get("thesis_data", ""), ours_data)) + " |")
    if missing:
        lines += ["", "Not produced in that run:", ""]
        lines += [f"- `{e['name']}` ({_cell(e['thesis'])}): {_cell(e['reason'])}" for e in missing]
    return "\n".join(lines)


def load_report(path: Path) -> dict:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            report = json.load(fh)
    except ValueError as exc:
        raise DataFormatError(path, f"not a report JSON: {exc}") from None
    if not isinstance(report, dict) or "experiments" not in report:
        raise DataFormatError(path, "not a learn2drive report (no 'experiments')")
    return report


def update_readme(readme: Path, report: dict) -> Path:
    """Replace the block between the markers in ``readme`` by the table of ``report``."""
    readme = Path(readme)
    text = readme.read_text(encoding="utf-8")
    block = f"{START}\n{results_table(report)}\n{END}"
    if START in text and END in text:
        head, rest = text.split(START, 1)
        if END not in rest:
            raise DataFormatError(readme, f"{END} comes before {START}")
        _, tail = rest.split(END, 1)
        text = head + block + tail
    elif START in text or END in text:
        raise DataFormatError(readme, f"only one of the markers {START} / {END} is present")
    else:
        text = text.rstrip("\n") + "\n\n## Results: thesis vs learn2drive\n\n" + block + "\n"
    write_text_atomic(readme, text)
    return readme
