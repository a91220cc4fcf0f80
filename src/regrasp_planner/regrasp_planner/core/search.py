"""k-nearest roadmap graphs and A* with lazily checked edges (lazy PRM).

A graph is built over nodes in some joint space (7-D arm, or 21-D full) with scipy's
KD-tree; edge costs are computed for every edge at once (``CostModel``), then A* runs
over the graph with every unchecked edge assumed free.  The edges of the path found are
checked in one batch (``edge_check``); colliding edges are removed and the search runs
again, until a path survives or the rounds / time run out.  Edge results are memoised
in ``EdgeMemo`` by node-pair keys, so the caller decides what may be reused.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray
from regrasp_common.core.unique import unique_first_inverse, unique_keys  # noqa: F401  (re-exported)

_LOG = logging.getLogger(__name__)
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Graph:
    """Undirected graph in CSR form (each edge stored in both directions)."""

    indptr: IntArray
    """(N + 1,) row offsets."""
    indices: IntArray
    """(2E,) neighbour of each directed entry."""

    @property
    def num_nodes(self) -> int:
        return int(self.indptr.size - 1)

    def sources(self) -> IntArray:
        """(2E,) the source node of each directed entry."""
        return np.repeat(np.arange(self.num_nodes), np.diff(self.indptr))


def knn_graph(points: FloatArray, k: int, *, usable: NDArray[np.bool_] | None = None,
              extra_pairs: IntArray | None = None) -> Graph:
    """Connect every usable node to its ``k`` nearest usable neighbours (plus ``extra_pairs`` (P, 2))."""
    n = points.shape[0]
    ids = np.arange(n) if usable is None else np.flatnonzero(usable)
    pairs = [np.zeros((0, 2), np.int64)]
    if ids.size >= 2:
        tree = cKDTree(points[ids])
        _, nn = tree.query(points[ids], k=min(k + 1, ids.size))
        src = np.repeat(ids, nn.shape[1] - 1)
        dst = ids[nn[:, 1:].reshape(-1)]
        pairs.append(np.stack([src, dst], axis=1))
    if extra_pairs is not None and len(extra_pairs):
        pairs.append(np.asarray(extra_pairs, dtype=np.int64).reshape(-1, 2))
    both = np.concatenate(pairs)
    both = both[both[:, 0] != both[:, 1]]
    keys = unique_keys(np.concatenate([both[:, 0] * n + both[:, 1], both[:, 1] * n + both[:, 0]]))
    src, dst = keys // n, keys % n
    indptr = np.zeros(n + 1, np.int64)
    indptr[1:] = np.cumsum(np.bincount(src, minlength=n))
    return Graph(indptr, dst.astype(np.int64))


@dataclass
class EdgeMemo:
    """Memoised edge results keyed by (min, max) node keys: True free, False blocked."""

    results: dict[tuple[int, int], bool] = field(default_factory=dict)

    def blocked_mask(self, sources: IntArray, targets: IntArray) -> NDArray[np.bool_]:
        """(M,) which of the edges sources[i]-targets[i] are memoised as blocked (vectorised)."""
        bad = np.array([key for key, ok in self.results.items() if not ok], dtype=np.int64).reshape(-1, 2)
        if bad.shape[0] == 0 or sources.size == 0:
            return np.zeros(sources.size, dtype=bool)
        scale = int(max(bad.max(), sources.max(), targets.max())) + 1
        lo, hi = np.minimum(sources, targets), np.maximum(sources, targets)
        return np.isin(lo * scale + hi, bad[:, 0] * scale + bad[:, 1])

    @staticmethod
    def key(a: int, b: int) -> tuple[int, int]:
        return (a, b) if a < b else (b, a)

    def get(self, a: int, b: int) -> bool | None:
        return self.results.get(self.key(a, b))

    def set(self, a: int, b: int, value: bool) -> None:
        self.results[self.key(a, b)] = value


@dataclass(frozen=True)
class SearchResult:
    path: list[int] | None
    """Node ids from start to goal, or None."""
    expanded: int
    """Nodes expanded over all A* rounds."""
    rounds: int
    edges_checked: int
    reason: str = ""


class BudgetExceeded(Exception):
    """The planning time budget ran out."""


def cost_to_go(graph: Graph, cost: FloatArray, goal: int | IntArray, *,
               terminal: FloatArray | None = None) -> FloatArray:
    """Exact cheapest cost (N,) from every node to a goal (plus its terminal cost) on ``graph``
    with every entry assumed free: a backward Dijkstra (scipy) from the virtual goal.

    The lazy search's heuristic: edges found blocked later only raise the true cost-to-go,
    so it stays admissible, and it is consistent on every subgraph (h(u) ≤ c(u, v) + h(v)
    for each entry by construction), whatever the J̄ discounts — unlike β·d, which
    overestimates where J̄ < 1. Unreachable nodes get +inf.
    """
    n = graph.num_nodes
    goals = np.atleast_1d(np.asarray(goal, dtype=np.int64))
    extra = np.zeros(goals.size) if terminal is None else np.asarray(terminal, dtype=np.float64).reshape(-1)
    finite = np.isfinite(cost)
    sources, targets = graph.sources()[finite], graph.indices[finite]
    # Reversed entries (target -> source) plus the virtual goal n -> each goal; csgraph drops
    # explicit zeros, so zero costs are stored as the smallest positive float.
    weights = np.maximum(np.concatenate([cost[finite], extra]), np.finfo(float).tiny)
    rows = np.concatenate([targets, np.full(goals.size, n)])
    cols = np.concatenate([sources, goals])
    matrix = csr_matrix((weights, (rows, cols)), shape=(n + 1, n + 1))
    distance = dijkstra(matrix, directed=True, indices=n)
    return np.asarray(distance[:n], dtype=np.float64)


def astar(graph: Graph, cost: FloatArray, heuristic: FloatArray, start: int, goal: int | IntArray,
          blocked: NDArray[np.bool_], *, terminal: FloatArray | None = None) -> tuple[list[int] | None, int]:
    """A* over ``graph`` with directed entry costs ``cost`` (2E,), skipping ``blocked`` entries.

    ``goal``: one node or several (G,); with several, a virtual goal joins every one of them
    with cost ``terminal`` (G,) (default 0), so the search picks goal and route together.
    A node whose cost-to-come improves after it was expanded is re-opened, so the path is the
    cheapest on the graph whenever the heuristic is admissible (with a consistent heuristic,
    ``cost_to_go``, no re-opening ever happens). Nodes with an infinite heuristic cannot
    reach a goal and are skipped.

    Returns the node path (start … the goal reached; or None) and the number of expansions.
    """
    usable = (~blocked) & np.isfinite(cost)
    return _astar_lists(graph.indptr.tolist(), graph.indices.tolist(), np.where(usable, cost, np.inf).tolist(),
                        heuristic.tolist() + [0.0], start, goal, terminal)


def _astar_lists(indptr: list[int], indices: list[int], cost_list: list[float], h: list[float], start: int,
                 goal: int | IntArray, terminal: FloatArray | None) -> tuple[list[int] | None, int]:
    """``astar`` on the graph as Python lists (blocked entries already +inf in ``cost_list``;
    ``h`` has the virtual goal's 0 appended), so lazy rounds convert the arrays only once."""
    n = len(indptr) - 1
    goals = np.atleast_1d(np.asarray(goal, dtype=np.int64))
    extra = np.zeros(goals.size) if terminal is None else np.asarray(terminal, dtype=np.float64).reshape(-1)
    if extra.shape != goals.shape:
        raise InvalidInputError("one terminal cost per goal")
    goal_cost = {int(g): float(t) for g, t in zip(goals.tolist(), extra.tolist())}
    virtual = n
    g = [float("inf")] * (n + 1)
    parent = [-1] * (n + 1)
    closed = [False] * (n + 1)
    g[start] = 0.0
    heap = [(h[start], start)]
    expanded = 0
    inf = float("inf")
    while heap:
        f, u = heapq.heappop(heap)
        if closed[u] or f > g[u] + h[u]:
            continue  # a stale entry
        closed[u] = True
        expanded += 1
        if u == virtual:
            path = [parent[virtual]]
            while parent[path[-1]] >= 0:
                path.append(parent[path[-1]])
            return path[::-1], expanded
        gu = g[u]
        if u in goal_cost:
            candidate = gu + goal_cost[u]
            if candidate < g[virtual]:
                g[virtual] = candidate
                parent[virtual] = u
                heapq.heappush(heap, (candidate, virtual))
        for e in range(indptr[u], indptr[u + 1]):
            c = cost_list[e]
            if c == inf:
                continue
            v = indices[e]
            candidate = gu + c
            if candidate < g[v] and h[v] != inf:
                g[v] = candidate
                parent[v] = u
                closed[v] = False  # re-open (never needed with a consistent heuristic)
                heapq.heappush(heap, (candidate + h[v], v))
    return None, expanded


def lazy_search(graph: Graph, cost: FloatArray, heuristic: FloatArray, start: int, goal: int | IntArray, *,
                edge_check: Callable[[IntArray, IntArray], NDArray[np.bool_]],
                known: Callable[[int, int], bool | None], remember: Callable[[int, int, bool], None],
                max_rounds: int, deadline: float, blocked: NDArray[np.bool_] | None = None,
                terminal: FloatArray | None = None) -> SearchResult:
    """Lazy PRM query: A*, check the path's unknown edges in one batch, repeat.

    Args:
        graph, cost, heuristic: the roadmap, its directed entry costs and h per node.
        goal, terminal: one goal node, or several with their terminal costs (``astar``).
        edge_check: (a (M,), b (M,)) node ids -> (M,) free; called only for unknown edges.
        known: memo lookup of an edge (None = unknown); remember: store a result.
        max_rounds: largest number of A* rounds.
        deadline: ``time.monotonic()`` after which ``BudgetExceeded`` is raised.
        blocked: (2E,) entries known to collide before the search (default none).
    """
    goals = np.atleast_1d(np.asarray(goal, dtype=np.int64))
    if not (0 <= start < graph.num_nodes and goals.size and np.all((goals >= 0) & (goals < graph.num_nodes))):
        raise InvalidInputError("start or goal is not a node of the graph")
    blocked = np.zeros(graph.indices.size, dtype=bool) if blocked is None else np.array(blocked, dtype=bool)
    expanded = checked = 0
    # The graph as Python lists once for all rounds; entries found blocked become +inf in place
    # (what ``astar`` would rebuild from ``blocked`` every round).
    indptr, indices = graph.indptr.tolist(), graph.indices.tolist()
    cost_list = np.where((~blocked) & np.isfinite(cost), cost, np.inf).tolist()
    h = heuristic.tolist() + [0.0]
    for round_index in range(1, max_rounds + 1):
        if time.monotonic() > deadline:
            raise BudgetExceeded("time budget exceeded during the roadmap search")
        path, count = _astar_lists(indptr, indices, cost_list, h, start, goals, terminal)
        expanded += count
        if path is None:
            return SearchResult(None, expanded, round_index, checked, "no collision-free path in the roadmap")
        a = np.array(path[:-1], np.int64)
        b = np.array(path[1:], np.int64)
        unknown = np.array([known(int(x), int(y)) is None for x, y in zip(a, b)], dtype=bool)
        if np.any(unknown):
            free = edge_check(a[unknown], b[unknown])
            checked += int(unknown.sum())
            for x, y, ok in zip(a[unknown].tolist(), b[unknown].tolist(), free.tolist()):
                remember(x, y, bool(ok))
        bad = [(x, y) for x, y in zip(a.tolist(), b.tolist()) if known(x, y) is False]
        if not bad:
            return SearchResult(path, expanded, round_index, checked)
        for x, y in bad:
            for u, v in ((x, y), (y, x)):
                lo, hi = graph.indptr[u], graph.indptr[u + 1]
                pos = lo + int(np.searchsorted(graph.indices[lo:hi], v))
                blocked[pos] = True
                cost_list[pos] = math.inf
    return SearchResult(None, expanded, max_rounds, checked, f"no verified path after {max_rounds} lazy rounds")
