"""The search on hand-built graphs: a consistent heuristic, re-opening, the informative detour, multi-goal A*."""

from __future__ import annotations

import heapq

import numpy as np

from regrasp_planner.core.search import Graph, astar, cost_to_go, knn_graph


def _graph(n: int, edges: dict[tuple[int, int], float]) -> tuple[Graph, np.ndarray]:
    """An undirected graph with the given edge costs (the same both ways)."""
    pairs = np.array(list(edges), dtype=np.int64)
    graph = knn_graph(np.zeros((n, 1)), 2, usable=np.zeros(n, bool), extra_pairs=pairs)
    cost = np.array([edges.get((a, b), edges.get((b, a), np.inf))
                     for a, b in zip(graph.sources().tolist(), graph.indices.tolist())])
    return graph, cost


def _dijkstra(graph: Graph, cost: np.ndarray, start: int, goals: dict[int, float]) -> float:
    """Cheapest cost from ``start`` to any goal plus its terminal cost (reference)."""
    best = [np.inf] * graph.num_nodes
    best[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        g, u = heapq.heappop(heap)
        if g > best[u]:
            continue
        for e in range(graph.indptr[u], graph.indptr[u + 1]):
            v = int(graph.indices[e])
            if g + cost[e] < best[v]:
                best[v] = g + cost[e]
                heapq.heappush(heap, (best[v], v))
    return min(best[g] + t for g, t in goals.items())


def _path_cost(graph: Graph, cost: np.ndarray, path: list[int]) -> float:
    total = 0.0
    for a, b in zip(path[:-1], path[1:]):
        lo, hi = graph.indptr[a], graph.indptr[a + 1]
        total += float(cost[lo + int(np.flatnonzero(graph.indices[lo:hi] == b)[0])])
    return total


def _detour_world() -> tuple[Graph, np.ndarray, np.ndarray, np.ndarray]:
    """Start 0 and goal 5 on a line; the direct route 0-1-5 is plain, the detour 0-2-3-4-5 is
    longer but runs where the hypotheses disagree (J̄ = 0.3 on its edges)."""
    points = np.array([[0.0, 0.0], [0.5, 0.0], [0.2, 0.4], [0.5, 0.5], [0.8, 0.4], [1.0, 0.0]])
    edges = {(0, 1): 1.0, (1, 5): 1.0, (0, 2): 1.0, (2, 3): 1.0, (3, 4): 1.0, (4, 5): 1.0}
    jbar = {(0, 2): 0.3, (2, 3): 0.3, (3, 4): 0.3, (4, 5): 0.3}
    length = {key: float(np.linalg.norm(points[key[0]] - points[key[1]])) for key in edges}
    graph, cost = _graph(len(points), {key: length[key] * jbar.get(key, 1.0) for key in edges})
    _, plain = _graph(len(points), length)  # same pairs, so the same entry order
    heuristic = np.linalg.norm(points - points[5], axis=1)  # β·d with β = 1: the undiscounted distance
    return graph, cost, plain, heuristic


def test_the_heuristic_is_consistent_with_discounted_costs() -> None:
    graph, cost, plain, heuristic = _detour_world()
    sources, targets = graph.sources(), graph.indices
    # β·d overestimates where J̄ discounts the edges: it is not consistent ...
    assert np.any(heuristic[sources] - heuristic[targets] > cost + 1e-12)
    # ... the exact cost-to-go on the optimistic graph is (h(u) ≤ c(u, v) + h(v) on every entry),
    # on any subgraph too (blocking edges only raises the true cost-to-go).
    for costs in (cost, plain):
        h = cost_to_go(graph, costs, 5)
        assert np.all(h[sources] - h[targets] <= costs + 1e-12)
        assert h[5] < 1e-300  # (zero costs are stored as the smallest positive float)
        assert all(abs(h[u] - _dijkstra(graph, costs, u, {5: 0.0})) < 1e-12 for u in range(graph.num_nodes))
    # With several goals and terminal costs it is the cost to the best goal, terminal included.
    h = cost_to_go(graph, cost, np.array([1, 5]), terminal=np.array([0.2, 0.0]))
    assert abs(h[0] - _dijkstra(graph, cost, 0, {1: 0.2, 5: 0.0})) < 1e-12 and h[1] == 0.2


def test_the_informative_detour_is_found_when_it_is_cheaper() -> None:
    graph, cost, plain, heuristic = _detour_world()
    blocked = np.zeros(cost.size, bool)
    optimum = _dijkstra(graph, cost, 0, {5: 0.0})
    # With the undiscounted heuristic β·d A* stops at the direct route (the old, greedy behaviour) ...
    greedy, _ = astar(graph, cost, heuristic, 0, 5, blocked)
    assert greedy == [0, 1, 5] and _path_cost(graph, cost, greedy) > optimum + 1e-9
    # ... with the consistent one it returns the cheapest path on the graph: the detour,
    path, _ = astar(graph, cost, cost_to_go(graph, cost, 5), 0, 5, blocked)
    assert path == [0, 2, 3, 4, 5]
    assert abs(_path_cost(graph, cost, path) - optimum) < 1e-12
    # also when an edge of it is blocked after the heuristic was computed (the lazy rounds):
    lo, hi = graph.indptr[3], graph.indptr[4]
    blocked[lo + int(np.flatnonzero(graph.indices[lo:hi] == 4)[0])] = True
    around, _ = astar(graph, cost, cost_to_go(graph, cost, 5), 0, 5, blocked)
    assert around == [0, 1, 5]
    # Under the plain cost the direct route is the cheapest and is kept.
    direct, _ = astar(graph, plain, cost_to_go(graph, plain, 5), 0, 5, np.zeros(cost.size, bool))
    assert direct == [0, 1, 5]


def test_a_node_closed_too_early_is_reopened() -> None:
    # Admissible but inconsistent: h(B) − h(A) = 5 > c(B, A) = 1. A is expanded first via S–A (g = 4),
    # then B finds A at g = 2: without re-opening the search would return S–A–G at 9.
    s, a, b, g = 0, 1, 2, 3
    graph, cost = _graph(4, {(s, a): 4.0, (s, b): 1.0, (b, a): 1.0, (a, g): 5.0})
    heuristic = np.array([0.0, 0.0, 5.0, 0.0])
    path, _ = astar(graph, cost, heuristic, s, g, np.zeros(cost.size, bool))
    assert path == [s, b, a, g] and _path_cost(graph, cost, path) == 7.0


def test_several_goals_are_chosen_with_their_terminal_costs() -> None:
    # Two entries: goal 2 is nearer (edge 1) but finishing there costs 3; goal 3 is farther (2) and free.
    graph, cost = _graph(4, {(0, 1): 1.0, (1, 2): 1.0, (1, 3): 2.0})
    heuristic = np.zeros(4)
    blocked = np.zeros(cost.size, bool)
    path, _ = astar(graph, cost, heuristic, 0, np.array([2, 3]), blocked, terminal=np.array([3.0, 0.0]))
    assert path == [0, 1, 3]
    path, _ = astar(graph, cost, heuristic, 0, np.array([2, 3]), blocked, terminal=np.array([0.5, 0.0]))
    assert path == [0, 1, 2]
    assert _dijkstra(graph, cost, 0, {2: 0.5, 3: 0.0}) == 2.5
    # Blocking the way to one goal leaves the other.
    lo, hi = graph.indptr[1], graph.indptr[2]
    to_two = lo + int(np.flatnonzero(graph.indices[lo:hi] == 2)[0])
    blocked[to_two] = True
    path, _ = astar(graph, cost, heuristic, 0, np.array([2, 3]), blocked, terminal=np.array([0.5, 0.0]))
    assert path == [0, 1, 3]
