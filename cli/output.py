"""Formatting helpers shared by the commands: JSON and plain tables."""

from __future__ import annotations

import json
import math

import click
import numpy as np


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def echo_json(data) -> None:
    click.echo(json.dumps(data, indent=1, default=_default))


def json_text(data, pad: str = "") -> str:
    """``data`` (plain JSON types) as indented JSON text, with each list of scalars on one
    line: the same document as ``json.dumps(data, indent=1)``, but written by json's C
    encoder (indent alone falls back to its pure-Python one: 35 ms for a plan's 300 kB
    against 12 ms; a 7-vector on 7 lines is also harder to read)."""
    inner = pad + " "
    if isinstance(data, dict) and data:
        items = (f"{inner}{json.dumps(k)}: {json_text(v, inner)}" for k, v in data.items())
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(data, list) and data and isinstance(data[0], dict | list):
        if all(type(r) is list for r in data):
            # rows of scalars: one C call. Written as one line per row only if the rows
            # hold no lists (one "[" a row), no dicts and no strings: then "], [" is only
            # ever between two rows (checked on the text: a scan of its items in Python
            # cost as much as writing it)
            text = json.dumps(data)
            if text.count("[") == len(data) + 1 and '"' not in text and "{" not in text:
                body = text[1:-1].replace("], [", "],\n" + inner + "[")
                return "[\n" + inner + body + "\n" + pad + "]"
        return "[\n" + ",\n".join(inner + json_text(v, inner) for v in data) + "\n" + pad + "]"
    return json.dumps(data)


def table(headers: list[str], rows: list[list]) -> str:
    """A left-aligned plain-text table."""
    cells = [[_cell(v) for v in r] for r in rows]
    widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip()]
    for r in cells:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    return "\n".join(lines)


def _cell(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3g}" if abs(v) < 1e-3 and v else f"{v:.3f}"
    return str(v)
