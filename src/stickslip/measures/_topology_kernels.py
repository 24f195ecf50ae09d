"""Numba kernels for persistent homology of weighted networks and exact W2 matching.

No I/O, no validation: `topology.py` checks the inputs and documents the conventions.
Superlevel filtration throughout: edges enter strongest first (rank 0 = strongest).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# --------------------------------------------------------------------------- persistence


@njit(cache=True)
def _find(parent, x):
    """Root of x with path halving."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def _adjacency(n, src, dst):
    """CSR adjacency (indptr (n+1,), nbr, erank) of the edges given in rank order.

    Returns also a flag: 0 ok, 1 self-loop, 2 duplicate edge.
    """
    n_e = len(src)
    deg = np.zeros(n + 1, dtype=np.int64)
    for r in range(n_e):
        deg[src[r] + 1] += 1
        deg[dst[r] + 1] += 1
    indptr = np.cumsum(deg)
    fill = indptr[:-1].copy()
    nbr = np.empty(2 * n_e, dtype=np.int64)
    erank = np.empty(2 * n_e, dtype=np.int64)
    for r in range(n_e):
        u, v = src[r], dst[r]
        nbr[fill[u]] = v
        erank[fill[u]] = r
        fill[u] += 1
        nbr[fill[v]] = u
        erank[fill[v]] = r
        fill[v] += 1
    stamp = np.full(n, -1, dtype=np.int64)
    flag = 0
    for u in range(n):
        for k in range(indptr[u], indptr[u + 1]):
            x = nbr[k]
            if x == u:
                flag = 1
            elif stamp[x] == u:
                flag = 2
            stamp[x] = u
    return indptr, nbr, erank, flag


@njit(cache=True)
def _union_find_pass(n, src, dst, w):
    """Elder-rule PD0 and the cycle-closing ('positive') edges, edges in rank order.

    Returns pd0 (k, 2) and positive (E,) bool. Zero-length pairs are not emitted.
    """
    parent = np.arange(n)
    birth = np.full(n, -1.0)  # birth of the component (valid at roots); -1: absent
    seen = np.zeros(n, dtype=np.bool_)
    positive = np.zeros(len(src), dtype=np.bool_)
    pts = np.empty((n, 2))
    k = 0
    for r in range(len(src)):
        u, v, wr = src[r], dst[r], w[r]
        if not seen[u] and not seen[v]:
            seen[u] = True
            seen[v] = True
            parent[v] = u
            birth[u] = wr
            continue
        if not seen[u] or not seen[v]:  # a new vertex joins at once: zero length
            new, old = (u, v) if not seen[u] else (v, u)
            seen[new] = True
            parent[new] = _find(parent, old)
            continue
        ru = _find(parent, u)
        rv = _find(parent, v)
        if ru == rv:
            positive[r] = True
            continue
        # elder rule: the younger (lower birth) dies; equal births: rv dies
        if birth[ru] < birth[rv]:
            ru, rv = rv, ru
        if birth[rv] > wr:
            pts[k, 0] = birth[rv]
            pts[k, 1] = wr
            k += 1
        parent[rv] = ru
    for x in range(n):
        if seen[x] and parent[x] == x and birth[x] > 0.0:
            pts[k, 0] = birth[x]
            pts[k, 1] = 0.0
            k += 1
    return pts[:k].copy(), positive


@njit(cache=True)
def _triangle_columns(r, lo, src, dst, indptr, nbr, erank, stamp, other, out):
    """Triangles whose youngest edge is rank r, as columns of their edge ranks >= lo.

    Writes rows (3 slots, -1 padded, descending) into out starting at 0; returns the count.
    stamp/other are (n,) work arrays (stamp uses the value r + 1).
    """
    u, v = src[r], dst[r]
    for k in range(indptr[u], indptr[u + 1]):
        if erank[k] < r:
            stamp[nbr[k]] = r + 1
            other[nbr[k]] = erank[k]
    cnt = 0
    for k in range(indptr[v], indptr[v + 1]):
        y = nbr[k]
        if erank[k] < r and stamp[y] == r + 1:
            if cnt >= out.shape[0]:
                return -1
            r1, r2 = other[y], erank[k]
            if r1 < r2:
                r1, r2 = r2, r1
            out[cnt, 0] = r
            out[cnt, 1] = r1 if r1 >= lo else -1
            out[cnt, 2] = r2 if r2 >= lo else -1
            cnt += 1
    return cnt


@njit(cache=True)
def _has_triangle(r, src, dst, indptr, nbr, erank, stamp):
    """True iff edge rank r is the youngest edge of some triangle."""
    u, v = src[r], dst[r]
    for k in range(indptr[u], indptr[u + 1]):
        if erank[k] < r:
            stamp[nbr[k]] = r + 1
    for k in range(indptr[v], indptr[v + 1]):
        if erank[k] < r and stamp[nbr[k]] == r + 1:
            return True
    return False


@njit(cache=True)
def _symdiff_desc(a, na, b, nb, out):
    """Symmetric difference of two strictly descending int arrays; returns its length."""
    i = 0
    j = 0
    k = 0
    while i < na and j < nb:
        if a[i] > b[j]:
            out[k] = a[i]
            i += 1
            k += 1
        elif a[i] < b[j]:
            out[k] = b[j]
            j += 1
            k += 1
        else:
            i += 1
            j += 1
    while i < na:
        out[k] = a[i]
        i += 1
        k += 1
    while j < nb:
        out[k] = b[j]
        j += 1
        k += 1
    return k


@njit(cache=True)
def _gf2_rank(cols, n_cols, lo, hi):
    """GF(2) rank of sparse columns (rows of `cols`, descending ranks in [lo, hi), -1 pad).

    Standard column reduction with pivot = largest rank; reduced columns are kept in a
    pool so that later columns can be reduced by them.
    """
    size = hi - lo
    owner_start = np.full(size, -1, dtype=np.int64)
    owner_len = np.zeros(size, dtype=np.int64)
    pool = np.empty(max(16, 3 * n_cols), dtype=np.int64)
    used = 0
    cur = np.empty(size, dtype=np.int64)
    tmp = np.empty(size, dtype=np.int64)
    rank = 0
    for c in range(n_cols):
        ncur = 0
        for s in range(3):
            if cols[c, s] >= 0:
                cur[ncur] = cols[c, s]
                ncur += 1
        while ncur > 0 and owner_start[cur[0] - lo] >= 0:
            p = cur[0] - lo
            st = owner_start[p]
            ncur = _symdiff_desc(cur, ncur, pool[st:], owner_len[p], tmp)
            cur, tmp = tmp, cur
        if ncur > 0:
            if used + ncur > len(pool):
                bigger = np.empty(2 * (used + ncur), dtype=np.int64)
                bigger[:used] = pool[:used]
                pool = bigger
            pool[used : used + ncur] = cur[:ncur]
            owner_start[cur[0] - lo] = used
            owner_len[cur[0] - lo] = ncur
            used += ncur
            rank += 1
    return rank


@njit(cache=True)
def _level_survivors(lo, hi, n_pos, src, dst, indptr, nbr, erank, stamp, other):
    """Number of loops born at the level of ranks [lo, hi) that outlive it (flag complex).

    = (#positive edges of the level) - rank_GF2(triangles of the level restricted to the
    level's edges); a single-edge level needs only the existence of one triangle.
    """
    if hi - lo == 1:
        return 0 if _has_triangle(lo, src, dst, indptr, nbr, erank, stamp) else 1
    buf = np.empty((64, 3), dtype=np.int64)
    cols = np.empty((64, 3), dtype=np.int64)
    n_cols = 0
    for r in range(lo, hi):
        while True:
            cnt = _triangle_columns(r, lo, src, dst, indptr, nbr, erank, stamp, other, buf)
            if cnt >= 0:
                break
            buf = np.empty((2 * buf.shape[0], 3), dtype=np.int64)
        if n_cols + cnt > cols.shape[0]:
            bigger = np.empty((2 * (n_cols + cnt), 3), dtype=np.int64)
            bigger[:n_cols] = cols[:n_cols]
            cols = bigger
        cols[n_cols : n_cols + cnt] = buf[:cnt]
        n_cols += cnt
    return n_pos - _gf2_rank(cols, n_cols, lo, hi)


@njit(cache=True)
def persistence_kernel(n, src, dst, w, flag):
    """PD0 and PD1 of the superlevel filtration; edges pre-sorted strongest first.

    n: number of vertices; src, dst: (E,) int64; w: (E,) float64 non-increasing;
    flag: fill triangles (clique complex) or not (plain graph).
    Returns (pd0 (k0, 2), pd1 (k1, 2), status) with status 0 ok, 1 self-loop, 2 duplicate.
    PD1 deaths are 0 (the paper's convention); zero-length points are dropped.
    """
    indptr, nbr, erank, status = _adjacency(n, src, dst)
    if status != 0:
        return np.empty((0, 2)), np.empty((0, 2)), status
    pd0, positive = _union_find_pass(n, src, dst, w)
    n_e = len(src)
    pd1 = np.zeros((n_e, 2))
    k = 0
    stamp = np.full(n, -1, dtype=np.int64)
    other = np.empty(n, dtype=np.int64)
    lo = 0
    while lo < n_e:
        hi = lo + 1
        while hi < n_e and w[hi] == w[lo]:
            hi += 1
        n_pos = 0
        for r in range(lo, hi):
            if positive[r]:
                n_pos += 1
        if n_pos > 0 and w[lo] > 0.0:
            keep = n_pos
            if flag:
                keep = _level_survivors(lo, hi, n_pos, src, dst, indptr, nbr, erank, stamp, other)
            for _ in range(keep):
                pd1[k, 0] = w[lo]
                k += 1
        lo = hi
    return pd0, pd1[:k].copy(), 0


# ----------------------------------------------------------------------------- matching
#
# W2^2 = min over partial matchings M of  sum_M c_ij + sum_{i free} da_i + sum_{j free} db_j,
# with c_ij the squared L-inf distance and da, db the squared distances to the diagonal.
# Equivalently maximise the gain sum_M g_ij, g_ij = da_i + db_j - c_ij, over matchings of
# the pairs with g_ij > 0. Its LP dual: y_i >= 0, z_j >= 0, y_i + z_j >= g_ij for ALL pairs,
# with complementary slackness (free points have zero potential, matched pairs are tight).
# The solver works on the usual square "diagonal-augmented" assignment problem restricted to
# candidate pairs P (rows: A, then a diagonal copy per B point; columns: B, then a diagonal
# copy per A point; the zero-cost diagonal-diagonal edges are kept only for pairs in P),
# whose optimum equals the maximum-gain matching on P. Its duals give y, z (see
# `w2_squared_kernel`), which are then checked against every pair.


@njit(cache=True)
def _heap_push(hk, hv, size, key, val):
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1


@njit(cache=True)
def _heap_pop(hk, hv, size):
    """Remove the minimum (moved to index `size - 1`); returns the new size."""
    size -= 1
    hk[0], hk[size] = hk[size], hk[0]
    hv[0], hv[size] = hv[size], hv[0]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        c = left
        if left + 1 < size and hk[left + 1] < hk[left]:
            c = left + 1
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return size


@njit(cache=True)
def _greedy_start(indptr, cols, cost, u, col_of, row_of):
    """Row duals u = row minima (column duals 0); assign each row to a free argmin column."""
    for r in range(len(indptr) - 1):
        best = np.inf
        arg = -1
        for k in range(indptr[r], indptr[r + 1]):
            c = cols[k]
            if cost[k] < best or (cost[k] == best and row_of[c] < 0 and row_of[arg] >= 0):
                best = cost[k]
                arg = c
        u[r] = best
        if row_of[arg] < 0:
            row_of[arg] = r
            col_of[r] = arg


@njit(cache=True)
def _repair(indptr, cols, cost, u, v, col_of, row_of):
    """Make duals of an earlier solve feasible on a graph with more edges (a warm start).

    A row with an edge of negative reduced cost gets u = its least cost - v; if its
    matched edge is then no longer tight, the row is unmatched. Reduced costs are then
    >= 0 and matched edges tight again, all `_assignment_ssp` needs.
    """
    for r in range(len(indptr) - 1):
        low = u[r]
        for k in range(indptr[r], indptr[r + 1]):
            low = min(low, cost[k] - v[cols[k]])
        if low < u[r]:
            u[r] = low
            c = col_of[r]
            if c >= 0:
                row_of[c] = -1
                col_of[r] = -1


@njit(cache=True)
def _assignment_ssp(indptr, cols, cost, u, v, col_of, row_of):
    """Complete a min-cost perfect assignment on a sparse square graph, with optimal duals.

    Starts from duals u, v (reduced costs cost - u - v >= 0) and a partial matching
    (col_of, row_of, -1 = free) whose edges are tight, e.g. from `_greedy_start` or
    `_repair`; all four are updated in place. Shortest augmenting paths from each free
    row (Dijkstra on reduced costs, binary heap). The graph must admit a perfect
    assignment.
    """
    nn = len(indptr) - 1
    dist = np.full(nn, np.inf)
    done = np.zeros(nn, dtype=np.bool_)
    pred = np.empty(nn, dtype=np.int64)
    touched = np.empty(nn, dtype=np.int64)
    srows = np.empty(nn, dtype=np.int64)
    rowd = np.empty(nn)
    hk = np.empty(len(cols) + 1)
    hv = np.empty(len(cols) + 1, dtype=np.int64)
    for root in range(nn):
        if col_of[root] >= 0:
            continue
        n_touch = 0
        n_rows = 1
        srows[0] = root
        rowd[root] = 0.0
        i = root
        di = 0.0
        size = 0
        sink = -1
        while sink < 0:
            for k in range(indptr[i], indptr[i + 1]):
                c = cols[k]
                if done[c]:
                    continue
                d = di + cost[k] - u[i] - v[c]
                if d < dist[c]:
                    if dist[c] == np.inf:
                        touched[n_touch] = c
                        n_touch += 1
                    dist[c] = d
                    pred[c] = i
                    if row_of[c] < 0 and d <= di:  # a free column at the minimum distance
                        sink = c
                        break
                    size = _heap_push(hk, hv, size, d, c)
            if sink >= 0:
                break
            c = -1
            while size > 0:
                size = _heap_pop(hk, hv, size)
                cand = hv[size]
                if not done[cand] and hk[size] == dist[cand]:
                    c = cand
                    break
            if c < 0:
                raise ValueError("no perfect assignment")
            done[c] = True
            if row_of[c] < 0:
                sink = c
                break
            i = row_of[c]
            di = dist[c]
            srows[n_rows] = i
            rowd[i] = di
            n_rows += 1
        big_d = dist[sink]
        for t in range(n_rows):
            u[srows[t]] += big_d - rowd[srows[t]]
        for t in range(n_touch):
            c = touched[t]
            if done[c]:
                v[c] -= big_d - dist[c]
            dist[c] = np.inf
            done[c] = False
        c = sink
        while True:
            i = pred[c]
            row_of[c] = i
            nxt = col_of[i]
            col_of[i] = c
            if i == root:
                break
            c = nxt


@njit(cache=True)
def _diag_cost(b, d):
    h = 0.5 * (b - d)
    return h * h


@njit(cache=True)
def _pair_cost(b1, d1, b2, d2):
    h = max(abs(b1 - b2), abs(d1 - d2))
    return h * h


@njit(cache=True)
def _candidate_csr(n, pi, pj, ab, ad, bb, bd):
    """Per-A CSR (indptr, cols) of the candidate pairs, deduplicated, gain > 0 only."""
    cnt = np.zeros(n + 1, dtype=np.int64)
    for p in range(len(pi)):
        cnt[pi[p] + 1] += 1
    indptr = np.cumsum(cnt)
    fill = indptr[:-1].copy()
    cols = np.empty(len(pi), dtype=np.int64)
    for p in range(len(pi)):
        cols[fill[pi[p]]] = pj[p]
        fill[pi[p]] += 1
    out_ptr = np.zeros(n + 1, dtype=np.int64)
    out_cols = np.empty(len(pi), dtype=np.int64)
    seen = np.full(len(bb), -1, dtype=np.int64)
    k = 0
    for i in range(n):
        da = _diag_cost(ab[i], ad[i])
        for j in cols[indptr[i] : indptr[i + 1]]:
            if seen[j] != i:
                seen[j] = i
                g = da + _diag_cost(bb[j], bd[j]) - _pair_cost(ab[i], ad[i], bb[j], bd[j])
                if g > 0.0:
                    out_cols[k] = j
                    k += 1
        out_ptr[i + 1] = k
    return out_ptr, out_cols[:k].copy()


@njit(cache=True)
def _augmented_graph(n, m, a_ptr, a_cols, ab, ad, bb, bd):
    """Square CSR (indptr, cols, cost) of the diagonal-augmented problem on the candidates.

    Rows 0..n-1: A_i -> B_j (j in P(i), squared L-inf cost), A_i -> diagonal copy m+i.
    Rows n+j: diagonal copy of B_j -> B_j, and -> m+i at cost 0 for every pair (i, j) in P.
    """
    nnz = a_ptr[n]
    deg_b = np.zeros(m, dtype=np.int64)
    for k in range(nnz):
        deg_b[a_cols[k]] += 1
    indptr = np.zeros(n + m + 1, dtype=np.int64)
    for i in range(n):
        indptr[i + 1] = indptr[i] + (a_ptr[i + 1] - a_ptr[i]) + 1
    for j in range(m):
        indptr[n + j + 1] = indptr[n + j] + deg_b[j] + 1
    cols = np.empty(indptr[n + m], dtype=np.int64)
    cost = np.empty(indptr[n + m])
    fill = indptr[:-1].copy()
    for i in range(n):
        for k in range(a_ptr[i], a_ptr[i + 1]):
            j = a_cols[k]
            cols[fill[i]] = j
            cost[fill[i]] = _pair_cost(ab[i], ad[i], bb[j], bd[j])
            fill[i] += 1
            r = n + j
            cols[fill[r]] = m + i
            cost[fill[r]] = 0.0
            fill[r] += 1
        cols[fill[i]] = m + i
        cost[fill[i]] = _diag_cost(ab[i], ad[i])
    for j in range(m):
        r = n + j
        cols[fill[r]] = j
        cost[fill[r]] = _diag_cost(bb[j], bd[j])
    return indptr, cols, cost


@njit(cache=True)
def _quantile_edges(values, n_side):
    """n_side + 1 cell edges at quantiles of `values` (first and last: -inf, inf)."""
    srt = np.sort(values)
    edges = np.empty(n_side + 1)
    edges[0], edges[n_side] = -np.inf, np.inf
    for c in range(1, n_side):
        edges[c] = srt[(c * len(srt)) // n_side]
    return edges


@njit(cache=True)
def _grid(xs, ys, n_side):
    """Points bucketed on an n_side x n_side grid with cells at quantiles of x and of y
    (about the same count per row and per column): (x edges, y edges, start
    (n_side^2 + 1,), members), members[start[c]:start[c + 1]] in cell c = row * n_side +
    column."""
    ex, ey = _quantile_edges(xs, n_side), _quantile_edges(ys, n_side)
    cell = np.empty(len(xs), dtype=np.int64)
    start = np.zeros(n_side * n_side + 1, dtype=np.int64)
    for p in range(len(xs)):
        cx = np.searchsorted(ex, xs[p], side="right") - 1
        cy = np.searchsorted(ey, ys[p], side="right") - 1
        cell[p] = cy * n_side + cx
        start[cell[p] + 1] += 1
    start = np.cumsum(start)
    fill = start[:-1].copy()
    members = np.empty(len(xs), dtype=np.int64)
    for p in range(len(xs)):
        members[fill[cell[p]]] = p
        fill[cell[p]] += 1
    return ex, ey, start, members


@njit(cache=True)
def _insert_nearest(best_d, best_j, count, k, d, j):
    """Insert (d, j) into the ascending list of the k nearest so far; returns the count."""
    if count == k and d >= best_d[k - 1]:
        return count
    p = count if count < k else k - 1
    while p > 0 and best_d[p - 1] > d:
        best_d[p] = best_d[p - 1]
        best_j[p] = best_j[p - 1]
        p -= 1
    best_d[p] = d
    best_j[p] = j
    return min(count + 1, k)


@njit(cache=True)
def _nearest_pairs(xb, xd, yb, yd, k):
    """Pairs (x, y) with y among the k nearest Y points of each X point, L-inf distance
    (exact, ties broken arbitrarily): rings of grid cells around the point's cell, until
    every cell outside the rings lies farther than the k-th distance found."""
    m = len(yb)
    k = min(k, m)
    side = max(1, int(np.sqrt(m / 2.0)))
    ex, ey, start, members = _grid(yb, yd, side)
    out_x = np.empty(len(xb) * k, dtype=np.int64)
    out_y = np.empty(len(xb) * k, dtype=np.int64)
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    w = 0
    for i in range(len(xb)):
        x, y = xb[i], xd[i]
        cx = np.searchsorted(ex, x, side="right") - 1
        cy = np.searchsorted(ey, y, side="right") - 1
        count = 0
        for ring in range(side):
            for gy in range(max(cy - ring, 0), min(cy + ring, side - 1) + 1):
                step = 2 * ring if abs(gy - cy) < ring else 1
                for gx in range(cx - ring, cx + ring + 1, step):
                    if 0 <= gx < side:
                        c = gy * side + gx
                        for t in range(start[c], start[c + 1]):
                            q = members[t]
                            d = max(abs(x - yb[q]), abs(y - yd[q]))
                            count = _insert_nearest(best_d, best_j, count, k, d, q)
            # the nearest point outside the rings done so far is at least this far
            outside = min(x - ex[max(cx - ring, 0)], ex[min(cx + ring + 1, side)] - x,
                          y - ey[max(cy - ring, 0)], ey[min(cy + ring + 1, side)] - y)  # fmt: skip
            if count == k and best_d[k - 1] <= outside:
                break
        for t in range(count):
            out_x[w] = i
            out_y[w] = best_j[t]
            w += 1
    return out_x[:w], out_y[:w]


@njit(cache=True)
def _violations_dense(ab, ad, bb, bd, y, z, tol, out_i, out_j):
    """All violated dual constraints y_i + z_j >= g_ij (O(nm) scan); returns the count.

    out_i, out_j must hold n * m entries.
    """
    db = np.empty(len(bb))
    for j in range(len(bb)):
        db[j] = _diag_cost(bb[j], bd[j])
    slack = np.empty(len(bb))
    nv = 0
    for i in range(len(ab)):
        da = _diag_cost(ab[i], ad[i])
        bad = 0
        for j in range(len(bb)):  # branch-free, so it vectorises
            s = y[i] + z[j] + _pair_cost(ab[i], ad[i], bb[j], bd[j])
            s -= da + db[j]
            slack[j] = s
            bad += s < -tol
        if bad:
            for j in range(len(bb)):
                if slack[j] < -tol:
                    out_i[nv] = i
                    out_j[nv] = j
                    nv += 1
    return nv


@njit(cache=True)
def _matching_cost(ab, ad, bb, bd, mate_a, mate_b):
    """Sum of squared costs of a partial matching (free points go to the diagonal)."""
    total = 0.0
    for i in range(len(ab)):
        j = mate_a[i]
        if j >= 0:
            total += _pair_cost(ab[i], ad[i], bb[j], bd[j])
        else:
            total += _diag_cost(ab[i], ad[i])
    for j in range(len(bb)):
        if mate_b[j] < 0:
            total += _diag_cost(bb[j], bd[j])
    return total


@njit(cache=True)
def _gain_duals(n, m, ab, ad, bb, bd, col_of, row_of, u, v):
    """Matching (mate_a, mate_b) and max-gain duals y, z from the augmented solution.

    y_i = reduced cost of A_i's diagonal edge, z_j = that of B_j's. For a pair (i, j) in P,
    y_i + z_j - g_ij = rc(A_i, B_j) + rc(copy_j, copy_i) >= 0; for a matched pair both
    terms vanish, because re-pairing the diagonal copies along M gives another optimal
    assignment and complementary slackness holds between any optimal primal and dual.
    """
    mate_a = np.full(n, -1, dtype=np.int64)
    mate_b = np.full(m, -1, dtype=np.int64)
    y = np.empty(n)
    z = np.empty(m)
    for i in range(n):
        if col_of[i] < m:
            mate_a[i] = col_of[i]
            mate_b[col_of[i]] = i
        y[i] = max(0.0, _diag_cost(ab[i], ad[i]) - u[i] - v[m + i])
    for j in range(m):
        z[j] = max(0.0, _diag_cost(bb[j], bd[j]) - u[n + j] - v[j])
    return mate_a, mate_b, y, z


@njit(cache=True)
def w2_squared_kernel(ab, ad, bb, bd, k, max_rounds):
    """Exact W2^2 (L-inf ground metric) between diagrams A = (ab, ad) and B = (bb, bd).

    Solves the matching on a candidate set (each point's k nearest points of the other
    diagram), then certifies optimality with the max-gain duals against ALL pairs;
    violated pairs are added and the problem re-solved, warm-started from the last duals,
    until none remain. Returns (w2^2, rounds, worst violation on candidate pairs relative
    to the cost scale); rounds = -1 if max_rounds was exhausted.
    """
    n, m = len(ab), len(bb)
    pi, pj = _nearest_pairs(ab, ad, bb, bd, k)
    qj, qi = _nearest_pairs(bb, bd, ab, ad, k)
    pi = np.concatenate((pi, qi))
    pj = np.concatenate((pj, qj))
    scale = 0.0
    for i in range(n):
        scale = max(scale, _diag_cost(ab[i], ad[i]))
    for j in range(m):
        scale = max(scale, _diag_cost(bb[j], bd[j]))
    scale = max(scale, 1e-300)
    tol = 8.0 * 2.220446049250313e-16 * scale
    out_i = np.empty(n * m, dtype=np.int64)
    out_j = np.empty(n * m, dtype=np.int64)
    u = np.zeros(n + m)
    v = np.zeros(n + m)
    col_of = np.full(n + m, -1, dtype=np.int64)
    row_of = np.full(n + m, -1, dtype=np.int64)
    rounds = 0
    while True:
        rounds += 1
        a_ptr, a_cols = _candidate_csr(n, pi, pj, ab, ad, bb, bd)
        indptr, cols, cost = _augmented_graph(n, m, a_ptr, a_cols, ab, ad, bb, bd)
        if rounds == 1:
            _greedy_start(indptr, cols, cost, u, col_of, row_of)
        else:
            _repair(indptr, cols, cost, u, v, col_of, row_of)
        _assignment_ssp(indptr, cols, cost, u, v, col_of, row_of)
        mate_a, mate_b, y, z = _gain_duals(n, m, ab, ad, bb, bd, col_of, row_of, u, v)
        nv = _violations_dense(ab, ad, bb, bd, y, z, tol, out_i, out_j)
        new = 0
        worst_in = 0.0
        for t in range(nv):
            i, j = out_i[t], out_j[t]
            present = False
            for q in range(a_ptr[i], a_ptr[i + 1]):
                if a_cols[q] == j:
                    present = True
            if present:  # rounding on a pair the solver already saw
                g = _diag_cost(ab[i], ad[i]) + _diag_cost(bb[j], bd[j])
                g -= _pair_cost(ab[i], ad[i], bb[j], bd[j])
                worst_in = max(worst_in, (g - y[i] - z[j]) / scale)
            else:
                out_i[new] = i
                out_j[new] = j
                new += 1
        if new == 0 or rounds >= max_rounds:
            total = _matching_cost(ab, ad, bb, bd, mate_a, mate_b)
            return total, (rounds if new == 0 else -1), worst_in
        pi = np.concatenate((pi, out_i[:new]))
        pj = np.concatenate((pj, out_j[:new]))


@njit(cache=True, error_model="numpy")
def _antidiagonal(up_left, up, left, out, a, b, da, db, count):
    """One anti-diagonal of the alignment DP: out[q] from the two diagonals before it.

    Cells of an anti-diagonal are independent, so this loop vectorises (SIMD); every cell
    does the same arithmetic, in the same order, as the row-by-row recurrence.
    """
    for q in range(count):
        t = a[q] - b[q]
        best = up_left[q] + t * t
        alt = up[q] + da[q]
        best = alt if alt < best else best
        alt = left[q] + db[q]
        best = alt if alt < best else best
        out[q] = best


@njit(cache=True, error_model="numpy")
def w2_squared_1d_kernel(a, b):
    """Exact W2^2 between diagrams whose deaths are all 0, births a (n,) and b (m,).

    Costs: |a_i - b_j|^2 for a pair, (x/2)^2 to the diagonal. For sorted a1 <= a2 and
    b1 <= b2, (a1-b1)^2 + (a2-b2)^2 - (a1-b2)^2 - (a2-b1)^2 = -2 (a2-a1)(b2-b1) <= 0, so an
    optimal matching can be uncrossed: it is monotone on the points it matches, i.e. an
    alignment of the two sorted sequences. Dynamic programming over alignments,
    R[i][j] = min(R[i-1][j-1] + (a_i - b_j)^2, R[i-1][j] + a_i^2/4, R[i][j-1] + b_j^2/4),
    swept by anti-diagonals k = i + j (three kept, each indexed by i): O(n m) time,
    O(n + m) memory.
    """
    a = np.sort(a)
    b = np.sort(b)
    n, m = len(a), len(b)
    da = 0.25 * a * a
    rev = b[::-1].copy()  # on anti-diagonal k, b_j = b[k - i - 1] = rev[m - k + i]
    drev = 0.25 * rev * rev
    diag = np.empty((3, n + 1))
    diag[1, 0] = 0.0  # k = 0
    first_col = 0.0  # R[k][0]
    first_row = 0.0  # R[0][k]
    older, old, new = 0, 1, 2
    for k in range(1, n + m + 1):
        lo, hi = max(1, k - m), min(n, k - 1)
        if hi >= lo:
            s = m - k + lo
            _antidiagonal(diag[older, lo - 1 :], diag[old, lo - 1 :], diag[old, lo:],
                          diag[new, lo:], a[lo - 1 :], rev[s:], da[lo - 1 :], drev[s:],
                          hi - lo + 1)  # fmt: skip
        if k <= m:
            first_row += drev[m - k]
            diag[new, 0] = first_row
        if k <= n:
            first_col += da[k - 1]
            diag[new, k] = first_col
        older, old, new = old, new, older
    return diag[old, n]
