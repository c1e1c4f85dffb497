"""
`python -m reactor_sim.tools.interface_doc [--check]`: the README's interface tables from the interface table.

Writes the topic, service and parameter tables of reactor_control.loop.interface between their markers in
README.md (``<!-- interface:topics -->`` ... ``<!-- /interface:topics -->``, the same for ``services`` and
``parameters``); ``--check`` changes nothing and exits 1 when the README's tables differ from the table's.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from reactor_control.loop.interface import NODES, SERVICES, TOPICS

README = Path(__file__).resolve().parents[2] / "README.md"


def cell(value) -> str:
    """Return a default or bound as the README shows it."""
    if value is None:
        return "required"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(cell(v) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def allowed(entry) -> str:
    """
    Return what a parameter accepts, as an interval whose ends say open or closed, or its choices.

    (0, inf]: > 0, inf allowed; [0.001, inf): >= 0.001 and finite.
    """
    if entry.choices:
        return " \\| ".join(entry.choices)
    if not entry.numeric:
        return ""
    if entry.low is None and entry.high is None:
        return "finite" if entry.finite else ""
    left = "(-inf" if entry.low is None else f"{'(' if entry.above else '['}{cell(entry.low)}"
    right = f"{cell(entry.high)}]" if entry.high is not None else ("inf)" if entry.finite or entry.type == "integer"
                                                                   else "inf]")
    return f"{left}, {right}"


def topics_table() -> str:
    lines = ["| topic | type | from → to | QoS | content |", "|---|---|---|---|---|"]
    for topic in TOPICS:
        route = f"{', '.join(topic.publishers)} → {', '.join(topic.subscribers)}".rstrip()
        lines.append(f"| `{topic.name}` | {topic.type.replace('/msg/', '/')} | {route} | {topic.qos} | "
                     f"{topic.content} |")
    return "\n".join(lines)


def services_table() -> str:
    lines = ["| node | service | type | a call |", "|---|---|---|---|"]
    lines += [f"| {service.node} | `{service.name}` | {service.type.replace('/srv/', '/')} | {service.effect} |"
              for service in SERVICES]
    return "\n".join(lines)


def parameters_table() -> str:
    lines = ["| node | parameter | type | default | allowed | changeable | description |",
             "|---|---|---|---|---|---|---|"]
    for node, entries in NODES.items():
        rows = []
        base = next((other for other, others in NODES.items() if other != node and len(others) < len(entries)
                     and entries[:len(others)] == others), None)
        if base is not None:
            rows.append(f"| | the {base} node's parameters | | | | | |")
            entries = entries[len(NODES[base]):]
        rows += [f"| | `{entry.name}` | {entry.type} | {cell(entry.default)} | {allowed(entry)} | "
                 f"{'no' if entry.read_only else 'yes'} | {entry.description.replace('|', '&#124;')} |"
                 for entry in entries]
        lines += [f"| {node} " + rows[0][2:]] + rows[1:]
    return "\n".join(lines)


TABLES = {"topics": topics_table, "services": services_table, "parameters": parameters_table}


def generated(text: str) -> str:
    """Return the README text with each table between its markers replaced by the generated one."""
    for name, table in TABLES.items():
        begin, end = f"<!-- interface:{name} -->", f"<!-- /interface:{name} -->"
        head, found, rest = text.partition(begin)
        if not found or end not in rest:
            raise SystemExit(f"{README}: markers {begin} ... {end} not found")
        text = f"{head}{begin}\n{table()}\n{end}{rest.partition(end)[2]}"
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m reactor_sim.tools.interface_doc",
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if README.md differs, change nothing")
    args = parser.parse_args(argv)
    text = README.read_text()
    new = generated(text)
    if args.check:
        if new != text:
            print(f"{README}: interface tables differ from reactor_control.loop.interface; run "
                  f"python -m reactor_sim.tools.interface_doc", file=sys.stderr)
            return 1
        return 0
    README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
