"""The regrasp graph of each part drawn like Wan & Harada's Fig. 4, as plain SVG text.

Input: a found plan's ``search["graphs"][part]`` (``RegraspGraph.describe``): its
circles (key, layer, placement, yaw_deg, evaluated, candidates, valid, reason), the
pruned nodes and the chosen path. One panel per part, three layers:

- top: the initial pose's circle;
- middle: one circle per (placement, yaw), grouped per placement;
- bottom: the goal's circle.

Each circle carries its grasp nodes as dots, a grasp always at the same angle on
every circle (so a transfer, one grasp in two circles, joins dots at one angle).
Node classes (also the dot style): ``path`` (on the chosen path, red),
``valid`` (evaluated, IK- and collision-feasible), ``unevaluated`` (assumed
feasible: the circle was never on a shortest path), ``invalid`` (evaluated,
infeasible) and ``pruned`` (a motion to it failed); the last two are grey.
The chosen path's transfers and regrasps are drawn as red lines.

Elements carry ``class`` and ``data-*`` attributes (layer, circle key, grasp) so
the figure can be checked by a program.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import escape

from planner.plans.planfile import PlanFileError, load_plan, require_found

MIN_W = 900  # [px] narrowest figure (it widens to fit the placement groups)
GROUP_GAP = 10.0  # [px] between placement groups
MARGIN = 20.0  # [px] left and right
BIG_R = 70.0  # [px] radius of the initial and goal circles
SMALL_R = 17.0  # [px] radius of the placement circles
COLS = 4  # yaw circles per row inside a placement group
STYLE = {
    "path": ("#d62728", 3.2),
    "valid": ("#2c7fb8", 1.9),
    "unevaluated": ("#9ecae1", 1.3),
    "invalid": ("#bdbdbd", 1.3),
    "pruned": ("#7f7f7f", 1.6),
}


def node_classes(circle: dict, pruned: set[tuple[str, int]], on_path: set[tuple[str, int]]):
    """[(grasp, class)] of one circle, grasps sorted; the classes of the module docstring."""
    key = circle["key"]
    valid = set(circle["valid"])
    grasps = sorted(set(circle["candidates"]) | valid | {g for k, g in pruned if k == key})
    out = []
    for g in grasps:
        if (key, g) in on_path:
            cls = "path"
        elif (key, g) in pruned:
            cls = "pruned"
        elif not circle["evaluated"]:
            cls = "unevaluated"
        else:
            cls = "valid" if g in valid else "invalid"
        out.append((g, cls))
    return out


class _Svg:
    def __init__(self) -> None:
        self.parts: list[str] = []

    def add(self, s: str) -> None:
        self.parts.append(s)

    def text(self, x, y, s, size=12, anchor="middle", weight="normal", fill="#222") -> None:
        self.add(
            f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}" '
            f'font-weight="{weight}" fill="{fill}">{escape(str(s))}</text>'
        )


def _groups(graph: dict) -> dict[int, list[dict]]:
    groups: dict[int, list[dict]] = {}
    for c in graph["circles"]:
        if c["layer"] == "middle":
            groups.setdefault(int(c["placement"]), []).append(c)
    return groups


GROUP_W = COLS * 2.6 * SMALL_R  # [px]


def _width(graph: dict) -> float:
    ng = max(1, len(_groups(graph)))
    return 2 * MARGIN + ng * GROUP_W + (ng - 1) * GROUP_GAP


def _panel(svg: _Svg, name: str, graph: dict, y0: float, W: float) -> float:
    """Draw one part's graph with its top at y0 [px], W [px] wide; returns its height.

    Long on purpose: one drawing, read top to bottom (layout, edges, nodes, path,
    legend); cutting it would only pass the layout between functions."""
    circles = graph["circles"]
    pruned = {(p["circle"], int(p["grasp"])) for p in graph.get("pruned", [])}
    path = [(p["circle"], int(p["grasp"])) for p in graph.get("path", [])]
    on_path = set(path)
    all_grasps = sorted({g for c in circles for g, _ in node_classes(c, pruned, on_path)})
    angle = {
        g: -math.pi / 2 + 2 * math.pi * i / max(1, len(all_grasps))
        for i, g in enumerate(all_grasps)
    }

    by_layer: dict[str, list[dict]] = {"init": [], "middle": [], "goal": []}
    for c in circles:
        by_layer.setdefault(c["layer"], []).append(c)
    groups = _groups(graph)

    size = graph.get("size", {})
    svg.text(
        20, y0 + 22,
        f"part {name}: {len(circles)} circles, {size.get('evaluated', '?')} evaluated, "
        f"{len(pruned)} nodes pruned, path " + " \u2192 ".join(f"{k}:g{g}" for k, g in path),
        size=15, anchor="start", weight="bold",
    )  # fmt: skip
    centre: dict[str, tuple[float, float, float]] = {}
    y_init = y0 + 50 + BIG_R
    centre.update({c["key"]: (W / 2, y_init, BIG_R) for c in by_layer["init"]})
    # middle layer: placement groups side by side, COLS yaws per row
    gw = GROUP_W
    rows = max([math.ceil(len(g) / COLS) for g in groups.values()] or [1])
    gh = rows * (2 * SMALL_R + 18) + 22
    ng = max(1, len(groups))
    gap = max(GROUP_GAP, (W - 2 * MARGIN - ng * gw) / (ng - 1)) if ng > 1 else 0.0
    x_left = (W - ng * gw - (ng - 1) * gap) / 2
    y_mid = y_init + BIG_R + 45
    for gi, (p, cs) in enumerate(sorted(groups.items())):
        gx = x_left + gi * (gw + gap)
        svg.add(
            f'<rect class="placement-group" data-placement="{p}" x="{gx:.1f}" y="{y_mid:.1f}" '
            f'width="{gw:.1f}" height="{gh:.1f}" rx="8" fill="#f4f4f4" stroke="#ccc"/>'
        )
        svg.text(gx + gw / 2, y_mid + 15, f"placement {p}", size=11)
        for k, c in enumerate(sorted(cs, key=lambda c: c["yaw_deg"])):
            r, col = divmod(k, COLS)
            cx = gx + (col + 0.5) * gw / COLS
            cy = y_mid + 22 + SMALL_R + r * (2 * SMALL_R + 18)
            centre[c["key"]] = (cx, cy, SMALL_R)
    y_goal = y_mid + gh + 45 + BIG_R
    centre.update({c["key"]: (W / 2, y_goal, BIG_R) for c in by_layer["goal"]})

    def at(key: str, g: int) -> tuple[float, float]:
        x, y, r = centre[key]
        a = angle[g]
        return x + r * math.cos(a), y + r * math.sin(a)

    labels = {"init": "initial pose", "middle": "placements x yaws", "goal": "goal"}
    for layer in ("init", "middle", "goal"):
        svg.add(f'<g class="layer" data-layer="{layer}">')
        if layer != "middle":
            for c in by_layer[layer]:
                x, y, r = centre[c["key"]]
                svg.text(x - r - 14, y + 4, labels[layer], size=13, anchor="end")
        else:
            svg.text(x_left, y_mid - 8, labels[layer], size=13, anchor="start")
        for c in by_layer[layer]:
            x, y, r = centre[c["key"]]
            tip = f"{c['key']}: placement {c['placement']}, yaw {c['yaw_deg']} deg"
            if c.get("reason"):
                tip += f"; {c['reason']}"
            stroke = "#555" if c["evaluated"] else "#aaa"
            svg.add(
                f'<g class="circle" data-key="{escape(c["key"])}" data-layer="{layer}" '
                f'data-evaluated="{str(bool(c["evaluated"])).lower()}"><title>{escape(tip)}</title>'
            )
            dash = "" if c["evaluated"] else ' stroke-dasharray="3,2"'
            svg.add(
                f'<circle class="ring" cx="{x:.1f}" cy="{y:.1f}" r="{r:.1f}" fill="none" '
                f'stroke="{stroke}" stroke-width="1.2"{dash}/>'
            )
            for g, cls in node_classes(c, pruned, on_path):
                fill, nr = STYLE[cls]
                nx, ny = at(c["key"], g)
                svg.add(
                    f'<circle class="node {cls}" data-grasp="{g}" cx="{nx:.1f}" cy="{ny:.1f}" '
                    f'r="{nr}" fill="{fill}"/>'
                )
            if layer == "middle":
                svg.text(x, y + r + 11, f"{c['yaw_deg']:g}\u00b0", size=8, fill="#666")
            svg.add("</g>")
        svg.add("</g>")
    # the chosen path: transfers join two circles at one grasp, regrasps bend through a centre
    svg.add('<g class="path">')
    for (k0, g0), (k1, g1) in zip(path[:-1], path[1:], strict=True):
        (x0, y0_), (x1, y1) = at(k0, g0), at(k1, g1)
        if k0 == k1:
            cx, cy, _ = centre[k0]
            d = f"M{x0:.1f},{y0_:.1f} Q{cx:.1f},{cy:.1f} {x1:.1f},{y1:.1f}"
            kind = "regrasp"
        else:
            d = f"M{x0:.1f},{y0_:.1f} L{x1:.1f},{y1:.1f}"
            kind = "transfer"
        svg.add(
            f'<path class="edge {kind}" d="{d}" fill="none" stroke="#d62728" '
            f'stroke-width="2.2" stroke-opacity="0.85"/>'
        )
    svg.add("</g>")
    return (y_goal + BIG_R + 25) - y0


def _legend(svg: _Svg, y: float) -> None:
    x = 20.0
    words = {
        "path": "chosen path",
        "valid": "valid grasp",
        "unevaluated": "not evaluated (assumed feasible)",
        "invalid": "infeasible (IK/collision)",
        "pruned": "pruned (motion failed)",
    }
    for cls, text in words.items():
        fill, r = STYLE[cls]
        svg.add(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{max(r, 3)}" fill="{fill}"/>')
        svg.text(x + 8, y + 4, text, size=12, anchor="start")
        x += 30 + 7 * len(text)


def graph_svg(doc: dict, where: str = "<plan>") -> str:
    """The figure of a found plan's regrasp graphs, as SVG text."""
    require_found(doc, "regrasp graph", where)
    graphs = doc.get("search", {}).get("graphs")
    if not isinstance(graphs, dict) or not graphs:
        raise PlanFileError(f"{where}: the plan's search has no 'graphs' to draw")
    for name, g in graphs.items():
        if not isinstance(g, dict) or not isinstance(g.get("circles"), list):
            raise PlanFileError(f"{where}: search.graphs.{name} has no circles")
    W = max([MIN_W] + [_width(g) for g in graphs.values()])
    svg = _Svg()
    y = 0.0
    for name, g in graphs.items():
        svg.add(f'<g class="part" data-part="{escape(name)}">')
        y += _panel(svg, name, g, y, W)
        svg.add("</g>")
        svg.add(
            f'<line x1="10" y1="{y - 8:.1f}" x2="{W - 10:.0f}" y2="{y - 8:.1f}" stroke="#ddd"/>'
        )
    _legend(svg, y + 12)
    h = y + 30
    head = (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{W:.0f}" height="{h:.0f}" '
        f'viewBox="0 0 {W:.0f} {h:.0f}" font-family="DejaVu Sans, Arial, sans-serif">'
        f'<rect width="100%" height="100%" fill="white"/>'
    )
    return "\n".join([head, *svg.parts, "</svg>"]) + "\n"


def write_graph(plan_path: str | Path, out: str | Path) -> Path:
    """Read a plan and write its regrasp-graph figure to ``out`` (.svg); returns the path."""
    doc = load_plan(plan_path)
    text = graph_svg(doc, str(plan_path))
    out = Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out
