"""planner.regrasp.graph on small hand-made graphs: costs, lazy evaluation, pruning, deferral."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspdb.errors import PlanningError
from graspdb.tolerances import QUALITY_COST, REGRASP_COST, TRANSFER_COST
from planner.regrasp.graph import (
    Circle,
    Layer,
    RegraspGraph,
    by_chain,
    chain_costs,
    path_cost,
    path_holds,
    prioritise,
    reachable,
)

Q = np.full(10, 1.0)  # every grasp of quality 1: the start/end edges cost nothing


def circles(init, mids, goal):
    """Circles with the given candidate grasps: init, middle ones m0, m1, ..., goal."""
    out = [Circle("init", Layer.INIT, np.eye(4), np.array(init, dtype=np.int64))]
    for i, m in enumerate(mids):
        out.append(Circle(f"m{i}", Layer.MIDDLE, np.eye(4), np.array(m, dtype=np.int64)))
    out.append(Circle("goal", Layer.GOAL, np.eye(4), np.array(goal, dtype=np.int64)))
    return out


def evaluate(graph: RegraspGraph, key: str, valid: list[int]) -> None:
    c = graph.circles[key]
    c.valid = {g: np.zeros(7) for g in valid}
    graph.set_valid(c)


def test_a_common_grasp_is_one_transfer():
    g = RegraspGraph(circles([1, 2], [[1, 2, 3]], [2, 3]), Q, per_circle=48)
    path = g.shortest()
    assert path == [("init", 2), ("goal", 2)]
    assert path_holds(path) == [(2, "init", "goal")]
    assert path_cost(path, Q) == pytest.approx(TRANSFER_COST)


def test_no_common_grasp_needs_a_regrasp_in_a_middle_circle():
    g = RegraspGraph(circles([1], [[1, 3]], [3]), Q, per_circle=48)
    path = g.shortest()
    assert path == [("init", 1), ("m0", 1), ("m0", 3), ("goal", 3)]
    holds = path_holds(path)
    assert holds == [(1, "init", "m0"), (3, "m0", "goal")]
    assert path_cost(path, Q) == pytest.approx(2 * TRANSFER_COST + REGRASP_COST)


def test_fewer_regrasps_win_over_shorter_chains():
    # Through m0 a single regrasp does it; through m1 and m2 it would take two.
    g = RegraspGraph(circles([1], [[1, 4], [1, 2], [2, 4]], [4]), Q, per_circle=48)
    path = g.shortest()
    assert len(path_holds(path)) == 2 and {k for k, _ in path} == {"init", "m0", "goal"}


def test_quality_breaks_ties_at_the_ends():
    q = np.array([0, 0.2, 0.9, 0, 0, 0, 0, 0, 0, 0])
    g = RegraspGraph(circles([1, 2], [], [1, 2]), q, per_circle=48)
    assert g.shortest() == [("init", 2), ("goal", 2)]
    assert path_cost(g.shortest(), q) == pytest.approx(TRANSFER_COST + QUALITY_COST * 2 * 0.1)


def test_evaluation_replaces_nodes_and_unevaluated_circles_offer_connections():
    g = RegraspGraph(circles([1, 2], [[5]], [3]), Q, per_circle=48)
    assert g.nodes_of("init") == [1, 2]
    evaluate(g, "init", [2])
    assert g.nodes_of("init") == [2]
    # the middle circle could not connect to the initial pose with its own candidates;
    # it is offered only what it stores, so nothing is added from init's grasps
    assert g.nodes_of("m0") == [5]
    evaluate(g, "goal", [3])
    assert g.shortest() is None
    # a circle whose candidates include the valid grasps gets them as nodes
    g2 = RegraspGraph(circles([2, 1], [[2, 3]], [3]), Q, per_circle=1)
    assert g2.nodes_of("m0") == [2]  # per_circle caps the optimistic nodes
    evaluate(g2, "goal", [3])
    assert g2.nodes_of("m0") == [2, 3]
    assert g2.shortest() == [("init", 2), ("m0", 2), ("m0", 3), ("goal", 3)]


def test_remove_prunes_for_good_and_search_again_finds_the_next_path():
    g = RegraspGraph(circles([1, 2], [], [1, 2]), np.array([0, 0.5, 0.9] + [0] * 7), 48)
    assert g.shortest() == [("init", 2), ("goal", 2)]
    g.remove(("goal", 2), "insert collides")
    assert g.shortest() == [("init", 1), ("goal", 1)]
    assert g.pruned == [("goal", 2, "insert collides")]
    g.remove(("goal", 1), "insert collides")
    assert g.shortest() is None
    assert g.restore_deferred() == 0  # pruned nodes never come back


def test_a_timed_out_node_is_deferred_then_restored():
    g = RegraspGraph(circles([1], [], [1]), Q, 48)
    evaluate(g, "init", [1])
    evaluate(g, "goal", [1])
    g.defer(("goal", 1), "transfer: RRTConnect found no path in 1.00 s")
    assert g.shortest() is None and g.size()["deferred"] == 1
    evaluate(g, "goal", [1])  # re-evaluation does not bring a deferred node back
    assert g.shortest() is None
    assert g.restore_deferred() == 1
    assert g.shortest() == [("init", 1), ("goal", 1)]
    assert not g.pruned


def test_path_holds_rejects_a_malformed_path():
    with pytest.raises(PlanningError, match="malformed"):
        path_holds([("init", 1), ("goal", 2)])
    assert path_holds([]) == [] and path_cost([], Q) == 0.0


def test_prioritise_takes_turns_between_preferred_circles():
    q = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    order = prioritise(np.arange(6), q, [{4, 5}, {2, 3}])
    assert order.tolist() == [4, 2, 5, 3, 0, 1]
    assert prioritise(np.array([3, 1, 2]), q, set()).tolist() == [1, 2, 3]


def _prioritise_by_hand(cands, quality, preferred):
    """prioritise as its docstring says it, one grasp at a time (the reference)."""
    by_q = sorted(int(g) for g in cands)
    by_q.sort(key=lambda g: -quality[g])
    groups = [preferred] if isinstance(preferred, set) else list(preferred)
    lists = [[g for g in by_q if g in grp] for grp in groups if grp]
    out: list[int] = []
    for k in range(max((len(x) for x in lists), default=0)):
        for lst in lists:
            if k < len(lst) and lst[k] not in out:
                out.append(lst[k])
    return out + [g for g in by_q if g not in out]


def test_prioritise_matches_the_turns_taken_one_grasp_at_a_time():
    rng = np.random.default_rng(3)
    for case in range(400):
        q = rng.integers(0, 4, size=60).astype(float)  # ties: the index breaks them
        cands = np.unique(rng.integers(0, 60, size=rng.integers(0, 40)))
        groups = [set(rng.integers(0, 70, size=rng.integers(0, 30)).tolist()) for _ in range(3)]
        preferred = groups[0] if case % 4 == 0 else groups[: case % 4]
        got = prioritise(cands, q, preferred)
        assert got.dtype == np.int64
        assert got.tolist() == _prioritise_by_hand(cands, q, preferred), case


def test_chain_costs_count_the_fewest_regrasps_over_the_model():
    # init {0}; placements {0, 1}, {1, 2}, {2, 3}; goal {3}: 0 -> 1 -> 2 -> 3 is three
    # regrasps; grasp 4 is in no placement, grasp 5 only where nothing joins it
    places = [np.array([0, 1]), np.array([1, 2]), np.array([2, 3]), np.array([5])]
    from_init, to_goal = chain_costs(np.array([0]), np.array([3]), places, 6)
    assert from_init.tolist() == [0, 1, 2, 3, np.inf, np.inf]
    assert to_goal.tolist() == [3, 2, 1, 0, np.inf, np.inf]
    assert by_chain(np.array([4, 5, 2, 0, 1]), to_goal).tolist() == [2, 1, 0, 4, 5]


def test_the_chain_grasps_first_keep_a_capped_graph_connected():
    # the initial pose's best grasps 0-3 are in no placement: its only way on is 8, put
    # down in the one placement, where the goal's grasps can be taken up; a cap of 4
    # grasps a circle leaves 8 out unless the chain grasps come first
    q = np.linspace(1.0, 0.1, 10)
    init, mid, goal = np.array([0, 1, 2, 3, 8]), np.arange(4, 10), np.array([4, 5, 6, 7, 9])
    ends = [set(init.tolist()), set(goal.tolist())]
    plain = circles(init, [prioritise(mid, q, ends)], goal)
    assert RegraspGraph(plain, q, 4).shortest() is None
    from_init, to_goal = chain_costs(init, goal, [mid], 10)
    at_mid = np.minimum(from_init + 1 + to_goal[mid].min(), from_init[mid].min() + 1 + to_goal)
    cs = circles(by_chain(init, to_goal), [by_chain(prioritise(mid, q, ends), at_mid)], goal)
    path = RegraspGraph(cs, q, 4).shortest()
    assert path_holds(path) == [(8, "init", "m0"), (4, "m0", "goal")]


def test_reachable_uses_the_robots_shoulder_and_reach():
    robot = SimpleNamespace(base=np.eye(4), shoulder_in_base=np.array([0, 0, 0.3]), reach=0.5)
    H = np.tile(np.eye(4), (3, 1, 1))
    H[:, :3, 3] = [[0.4, 0, 0.3], [0.6, 0, 0.3], [0, 0, 0.81]]
    assert reachable(H, robot).tolist() == [True, False, False]
    robot.base = np.eye(4)
    robot.base[:3, 3] = [0.5, 0, 0]  # the base moves the shoulder with it
    assert reachable(H, robot).tolist() == [True, True, False]


def _reference_cost(graph: RegraspGraph) -> float | None:
    """Dijkstra over the module doc's node graph (hubs and all), with networkx."""
    nx = pytest.importorskip("networkx")
    G = nx.Graph()
    for key, c in graph.circles.items():
        for g in graph.nodes_of(key):
            n = (key, g)
            G.add_edge(n, ("g", g), weight=TRANSFER_COST / 2)
            if c.layer is Layer.INIT:
                G.add_edge("start", n, weight=QUALITY_COST * (1 - graph.quality[g]))
            elif c.layer is Layer.GOAL:
                G.add_edge(n, "end", weight=QUALITY_COST * (1 - graph.quality[g]))
            else:
                G.add_edge(n, ("r", key), weight=REGRASP_COST / 2)
    try:
        return nx.dijkstra_path_length(G, "start", "end")
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        return None


@pytest.mark.parametrize("seed", range(40))
def test_shortest_is_the_weighted_shortest_path_of_the_node_graph(seed):
    """The search by regrasp levels costs exactly what Dijkstra on the full node graph
    costs, on random graphs (sparse and dense, with and without a path)."""
    rng = np.random.default_rng(seed)
    n_grasps, n_mid = int(rng.integers(5, 40)), int(rng.integers(0, 8))
    quality = rng.uniform(0, 1, n_grasps)
    density = rng.uniform(0.03, 0.3)

    def some():
        return np.flatnonzero(rng.uniform(size=n_grasps) < density)

    cs = circles(some(), [some() for _ in range(n_mid)], some())
    graph = RegraspGraph(cs, quality, per_circle=n_grasps)
    path = graph.shortest()
    ref = _reference_cost(graph)
    if ref is None:
        assert path is None
        return
    assert path is not None
    assert path_cost(path, quality) == pytest.approx(ref, abs=1e-9)
    holds = path_holds(path)  # a well-formed path through present nodes only
    for k, g in path:
        assert g in graph.nodes_of(k)
    assert path[0][0] == "init" and path[-1][0] == "goal" and len(holds) >= 1


def test_an_optimistic_search_counts_untried_grasps_and_proves_when_none_can_help():
    # init offers 1 and 2, goal 3 and 4; only m0 holds a bridge (2 -> 3)
    graph = RegraspGraph(circles([1, 2], [[2, 3], [5]], [3, 4]), Q, per_circle=8)
    for key, valid, order, cursor in (
        ("init", [1], [1, 2], 1),  # 2 not tried yet
        ("goal", [4], [4, 3], 1),  # 3 not tried yet
        ("m0", [], [2, 3], 0),  # neither tried
    ):
        c = graph.circles[key]
        c.order, c.cursor = np.array(order, dtype=np.int64), cursor
        evaluate(graph, key, valid)
    assert graph.shortest() is None  # nothing valid joins init and goal yet
    hope = graph.shortest(optimistic=True)
    assert hope == [("init", 2), ("m0", 2), ("m0", 3), ("goal", 3)]
    # the bridge 2 -> 3 fails where it was tried out of order: no path can exist now
    m0 = graph.circles["m0"]
    m0.checked |= {2, 3}
    graph.set_valid(m0)
    assert m0.untried() == frozenset()
    assert graph.shortest(optimistic=True) is None
    # an exhausted circle offers nothing untried
    init = graph.circles["init"]
    assert init.untried() == frozenset({2})
    init.exhausted = True
    assert init.untried() == frozenset()
