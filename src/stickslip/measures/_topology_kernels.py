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
# The solver works on candidate pairs P as a transportation problem with one diagonal node
# per side: rows A_0..A_{n-1} (supply 1) and DA = n (supply m), columns B_0..B_{m-1}
# (demand 1) and DB = m (demand n); edges A_i-B_j for (i, j) in P (cost c_ij), A_i-DB
# (da_i), DA-B_j (db_j, every j) and DA-DB (0, unbounded). Its optimum is the best matching
# on P; its duals give y, z (see `_gain_duals`), which are then checked against every pair.
# n >= m, so that DA can start by sending its m units to DB. state = [number of A points
# on the diagonal, flow DA-DB]; col_of (n,): column of each A row (FREE, B index, or m for
# DB); row_of (m,): row of each B column (FREE, A index, or n for DA).

FREE = -1
BIDS_PER_ROW = 5  # bids of the first-round auction, per A point


@njit(cache=True, inline="always")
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
def _greedy_start(indptr, cols, cost, da, db, u, v, col_of, row_of, state):
    """Initial duals and partial assignment (DA sends its m units to DB).

    A B point whose diagonal is no farther than every candidate partner goes to the
    diagonal (held by DA, v_j = db_j: tight). Then row duals u = least c - v (DB: da_i);
    each A row takes its argmin column, a B point if still free or DB if it has room.
    """
    n, m = len(indptr) - 1, len(row_of)
    least = db.copy()
    for k in range(indptr[n]):
        least[cols[k]] = min(least[cols[k]], cost[k])
    for j in range(m):
        if least[j] == db[j]:
            row_of[j] = n
            v[j] = db[j]
            state[1] -= 1
    for r in range(n):
        best = da[r]
        arg = m
        for k in range(indptr[r], indptr[r + 1]):
            c = cols[k]
            h = cost[k] - v[c]
            if h < best or (h == best and row_of[c] < 0 and arg < m and row_of[arg] >= 0):
                best = h
                arg = c
        u[r] = best
        if arg < m and row_of[arg] < 0:
            row_of[arg] = r
            col_of[r] = arg
        elif arg == m and state[0] + state[1] < n:
            col_of[r] = m
            state[0] += 1


@njit(cache=True)
def _bid(indptr, cols, cost, da, v, r):
    """Least and second least of the reduced row costs c - v of row r over its B columns and
    DB (index m): (u1, j1, u2)."""
    m = len(v) - 1
    u1 = da[r] - v[m]
    j1 = m
    u2 = np.inf
    for k in range(indptr[r], indptr[r + 1]):
        h = cost[k] - v[cols[k]]
        if h < u1:
            u2 = u1
            u1 = h
            j1 = cols[k]
        elif h < u2:
            u2 = h
    return u1, j1, u2


@njit(cache=True)
def _auction(indptr, cols, cost, da, u, v, col_of, row_of, state, max_bids):
    """Assign free A rows by bids (the augmenting row reduction of Jonker and Volgenant).

    A free row takes its least column at u = its second least c - v; a B column's v falls
    by the difference, so the edge is tight and every reduced cost stays >= 0, and the A
    row that held it becomes free and bids later (DA's unit, if DA held it, moves to DB);
    DB is taken while it has room. Stops after max_bids bids; rows left free (their least
    column needs room on DB that is not there) go to `_assignment_ssp`.
    """
    n, m = len(indptr) - 1, len(row_of)
    queue = np.empty(n + max_bids, dtype=np.int64)
    size = 0
    for r in range(n):
        if col_of[r] == FREE:
            queue[size] = r
            size += 1
    t = 0
    while t < size and t < max_bids:
        r = queue[t]
        t += 1
        u1, j1, u2 = _bid(indptr, cols, cost, da, v, r)
        if j1 == m:
            if state[0] + state[1] < n:
                u[r] = u1
                col_of[r] = m
                state[0] += 1
            continue
        old = row_of[j1]
        if old == n:  # DA's unit moves to DB, if it has room
            if state[0] + state[1] == n:
                continue
            state[1] += 1
        u[r] = u2
        v[j1] -= u2 - u1
        row_of[j1] = r
        col_of[r] = j1
        if 0 <= old < n:
            col_of[old] = FREE
            queue[size] = old
            size += 1


@njit(cache=True)
def _repair(indptr, cols, cost, da, u, v, col_of, row_of, state, rows):
    """Make the duals of an earlier solve feasible after edges were added to `rows` (a
    warm start): such a row with an edge of negative reduced cost gets u = its least
    cost - v and is unassigned (its assigned edge is then not tight). Reduced costs are
    then >= 0 and assigned edges tight, all `_assignment_ssp` needs."""
    m = len(row_of)
    for r in rows:
        low = da[r] - v[m]
        for k in range(indptr[r], indptr[r + 1]):
            low = min(low, cost[k] - v[cols[k]])
        if low < u[r]:
            u[r] = low
            c = col_of[r]
            if c == m:
                state[0] -= 1
            elif c >= 0:
                row_of[c] = FREE
            col_of[r] = FREE


@njit(cache=True, inline="always")
def _relax(x, d, p, dist, pred, touched, n_touch, hk, hv, size):
    """Lower node x's tentative distance to d (reached from p) if shorter; returns
    (n_touch, heap size, whether it was lowered)."""
    if d >= dist[x]:
        return n_touch, size, False
    if dist[x] == np.inf:
        touched[n_touch] = x
        n_touch += 1
    dist[x] = d
    pred[x] = p
    return n_touch, _heap_push(hk, hv, size, d, x), True


@njit(cache=True)
def _scan(i, d0, indptr, cols, cost, da, db, u, v, row_of, room, dist, done, pred, touched,
          n_touch, hk, hv, size):  # fmt: skip
    """Relax the residual edges out of row i (A_i, or DA = n), reached at distance d0.

    Returns (n_touch, heap size, sink): sink is a free column (or DB with room) reached at
    distance d0, the nearest possible, else -1.
    """
    n, m = len(indptr) - 1, len(row_of)
    base = d0 - u[i]
    if i < n:
        for k in range(indptr[i], indptr[i + 1]):
            c = cols[k]
            if not done[c]:
                n_touch, size, low = _relax(c, base + cost[k] - v[c], i, dist, pred, touched,
                                            n_touch, hk, hv, size)  # fmt: skip
                if low and row_of[c] < 0 and dist[c] <= d0:
                    return n_touch, size, c
        d_db = base + da[i] - v[m]
    else:
        for c in range(m):
            if row_of[c] != n and not done[c]:
                n_touch, size, low = _relax(c, base + db[c] - v[c], i, dist, pred, touched,
                                            n_touch, hk, hv, size)  # fmt: skip
                if low and row_of[c] < 0 and dist[c] <= d0:
                    return n_touch, size, c
        d_db = base - v[m]
    if not done[m]:
        n_touch, size, low = _relax(m, d_db, i, dist, pred, touched, n_touch, hk, hv, size)
        if low and room and dist[m] <= d0:
            return n_touch, size, m
    return n_touch, size, -1


@njit(cache=True)
def _augment(sink, root, pred, col_of, row_of, state):
    """Shift the assignment along the path root -> ... -> sink (pred: the row that reached
    each column, at m + 1 + r the column through which row r was reached)."""
    n, m = len(col_of), len(row_of)
    c = sink
    while True:
        r = pred[c]
        if c < m:
            row_of[c] = r
        else:
            state[0 if r < n else 1] += 1
        if r < n:
            col_of[r] = c
        if r == root:
            return
        c = pred[m + 1 + r]
        if c == m:
            state[0 if r < n else 1] -= 1


@njit(cache=True)
def _pop_valid(hk, hv, size, done, dist):
    """Pop heap entries until one is current (not done, key = its distance); returns
    (node or -1 when the heap is empty, heap size)."""
    while size > 0:
        size = _heap_pop(hk, hv, size)
        x = hv[size]
        if not done[x] and hk[size] == dist[x]:
            return x, size
    return -1, size


@njit(cache=True)
def _through_flow(x, d0, da, db, u, v, col_of, state, dist, done, pred, touched, n_touch,
                  hk, hv, size):  # fmt: skip
    """Relax the rows reached backwards through flow from column x (reached at d0): DA
    from a B column it holds, or, from a full DB, every A point on the diagonal and DA.
    These edges carry flow but need not be tight; the length is minus the reduced cost
    (>= 0, clipped for rounding). Returns (n_touch, heap size)."""
    n, m = len(col_of), len(v) - 1
    if x < m:
        if not done[m + 1 + n]:
            d = d0 + max(0.0, u[n] + v[x] - db[x])
            n_touch, size, _ = _relax(m + 1 + n, d, x, dist, pred, touched, n_touch, hk, hv,
                                      size)  # fmt: skip
        return n_touch, size
    for q in range(n):
        if col_of[q] == m:
            d = d0 + max(0.0, u[q] + v[m] - da[q])
            n_touch, size, _ = _relax(m + 1 + q, d, m, dist, pred, touched, n_touch, hk, hv,
                                      size)  # fmt: skip
    if state[1] > 0 and not done[m + 1 + n]:
        d = d0 + max(0.0, u[n] + v[m])
        n_touch, size, _ = _relax(m + 1 + n, d, m, dist, pred, touched, n_touch, hk, hv, size)
    return n_touch, size


@njit(cache=True)
def _assignment_ssp(indptr, cols, cost, da, db, u, v, col_of, row_of, state):
    """Complete the transportation problem from a partial solution, with optimal duals.

    Starts from duals u (n + 1, DA last), v (m + 1, DB last) with reduced costs >= 0 on
    every residual edge and a partial assignment whose A-B edges are tight, e.g. from
    `_greedy_start` or `_repair`; all are updated in place. Shortest augmenting paths from
    each free A row (Dijkstra on reduced costs over columns and rows, node ids: column c,
    row m + 1 + r; binary heap); a path ends at a free B column or at DB with room. The
    diagonal is one node per side: DB leads to every A point on it and to DA, DA to every
    B point (no plateau of interchangeable copies).
    """
    n, m = len(indptr) - 1, len(row_of)
    dist = np.full(m + n + 2, np.inf)
    done = np.zeros(m + n + 2, dtype=np.bool_)
    pred = np.empty(m + n + 2, dtype=np.int64)
    touched = np.empty(m + n + 2, dtype=np.int64)
    hk = np.empty(len(cols) + 2 * (n + m) + 2)  # at most one push per edge scanned
    hv = np.empty(len(cols) + 2 * (n + m) + 2, dtype=np.int64)
    for root in range(n):
        if col_of[root] != FREE:
            continue
        room = state[0] + state[1] < n
        x = m + 1 + root
        dist[x] = 0.0
        done[x] = True
        touched[0] = x
        n_touch, size, sink = _scan(root, 0.0, indptr, cols, cost, da, db, u, v, row_of, room,
                                    dist, done, pred, touched, 1, hk, hv, 0)  # fmt: skip
        while sink < 0:
            x, size = _pop_valid(hk, hv, size, done, dist)
            if x < 0:
                raise ValueError("no augmenting path")
            done[x] = True
            d0 = dist[x]
            if (x < m and row_of[x] < 0) or (x == m and room):
                sink = x
            elif x > m or (x < m and row_of[x] < n):
                r = x - m - 1
                if x < m:  # A_r holds x by a tight edge: reached at the same distance
                    r = row_of[x]
                    dist[m + 1 + r] = d0
                    done[m + 1 + r] = True
                    pred[m + 1 + r] = x
                    touched[n_touch] = m + 1 + r
                    n_touch += 1
                n_touch, size, sink = _scan(r, d0, indptr, cols, cost, da, db, u, v, row_of,
                                            room, dist, done, pred, touched, n_touch, hk, hv,
                                            size)  # fmt: skip
            else:
                n_touch, size = _through_flow(x, d0, da, db, u, v, col_of, state, dist, done,
                                              pred, touched, n_touch, hk, hv, size)  # fmt: skip
        big_d = dist[sink]
        for t in range(n_touch):
            x = touched[t]
            if done[x] and x <= m:
                v[x] -= big_d - dist[x]
            elif done[x]:
                u[x - m - 1] += big_d - dist[x]
            dist[x] = np.inf
            done[x] = False
        _augment(sink, root, pred, col_of, row_of, state)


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
    """Per-A CSR (indptr, cols, cost) of the candidate pairs, deduplicated, gain > 0 only;
    cost: the squared L-inf distance c_ij."""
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
    out_cost = np.empty(len(pi))
    seen = np.full(len(bb), -1, dtype=np.int64)
    k = 0
    for i in range(n):
        da = _diag_cost(ab[i], ad[i])
        for j in cols[indptr[i] : indptr[i + 1]]:
            if seen[j] != i:
                seen[j] = i
                c = _pair_cost(ab[i], ad[i], bb[j], bd[j])
                if da + _diag_cost(bb[j], bd[j]) - c > 0.0:
                    out_cols[k] = j
                    out_cost[k] = c
                    k += 1
        out_ptr[i + 1] = k
    return out_ptr, out_cols[:k].copy(), out_cost[:k].copy()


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
def _gain_duals(n, m, da, db, col_of, u, v):
    """Matching (mate_a, mate_b) and max-gain duals y, z from the transportation solution.

    y_i = da_i - u_i - v_DB (reduced cost of A_i -> DB), z_j = db_j - u_DA - v_j (that of
    DA -> B_j). For a pair (i, j) in P, y_i + z_j - g_ij = rc(A_i, B_j) + rc(DA, DB) >= 0;
    both vanish for a matched pair (DA -> DB then carries flow), and a point on the
    diagonal has zero dual (its edge to the diagonal carries flow, so it is tight).
    """
    mate_a = np.full(n, -1, dtype=np.int64)
    mate_b = np.full(m, -1, dtype=np.int64)
    y = np.empty(n)
    z = np.empty(m)
    for i in range(n):
        if 0 <= col_of[i] < m:
            mate_a[i] = col_of[i]
            mate_b[col_of[i]] = i
        y[i] = max(0.0, da[i] - u[i] - v[m])
    for j in range(m):
        z[j] = max(0.0, db[j] - u[n] - v[j])
    return mate_a, mate_b, y, z


@njit(cache=True)
def _new_violations(ab, ad, bb, bd, y, z, scale, indptr, cols, out_i, out_j, nv):
    """Keep in out_i, out_j (first nv entries on entry) the violated pairs that are not
    candidates yet; returns (their count, worst violation on candidate pairs relative to
    scale: rounding, since the solver had those pairs)."""
    new = 0
    worst_in = 0.0
    for t in range(nv):
        i, j = out_i[t], out_j[t]
        present = False
        for q in range(indptr[i], indptr[i + 1]):
            if cols[q] == j:
                present = True
        if present:
            g = _diag_cost(ab[i], ad[i]) + _diag_cost(bb[j], bd[j])
            g -= _pair_cost(ab[i], ad[i], bb[j], bd[j])
            worst_in = max(worst_in, (g - y[i] - z[j]) / scale)
        else:
            out_i[new] = i
            out_j[new] = j
            new += 1
    return new, worst_in


@njit(cache=True)
def _w2_squared_rounds(ab, ad, bb, bd, k, max_rounds):
    """`w2_squared_kernel`'s matching (mate_a, mate_b), rounds and slack, for n >= m
    points."""
    n, m = len(ab), len(bb)
    pi, pj = _nearest_pairs(ab, ad, bb, bd, k)
    qj, qi = _nearest_pairs(bb, bd, ab, ad, k)
    pi = np.concatenate((pi, qi))
    pj = np.concatenate((pj, qj))
    da = np.empty(n)
    db = np.empty(m)
    scale = 1e-300
    for i in range(n):
        da[i] = _diag_cost(ab[i], ad[i])
        scale = max(scale, da[i])
    for j in range(m):
        db[j] = _diag_cost(bb[j], bd[j])
        scale = max(scale, db[j])
    tol = 8.0 * 2.220446049250313e-16 * scale
    out_i = np.empty(n * m, dtype=np.int64)
    out_j = np.empty(n * m, dtype=np.int64)
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    col_of = np.full(n, FREE, dtype=np.int64)
    row_of = np.full(m, FREE, dtype=np.int64)
    state = np.array([0, m], dtype=np.int64)  # DA starts sending its m units to DB
    rounds = new = 0
    while True:
        rounds += 1
        indptr, cols, cost = _candidate_csr(n, pi, pj, ab, ad, bb, bd)
        if rounds == 1:
            _greedy_start(indptr, cols, cost, da, db, u, v, col_of, row_of, state)
            _auction(indptr, cols, cost, da, u, v, col_of, row_of, state, BIDS_PER_ROW * n)
        else:
            _repair(indptr, cols, cost, da, u, v, col_of, row_of, state, np.unique(out_i[:new]))
        _assignment_ssp(indptr, cols, cost, da, db, u, v, col_of, row_of, state)
        mate_a, mate_b, y, z = _gain_duals(n, m, da, db, col_of, u, v)
        nv = _violations_dense(ab, ad, bb, bd, y, z, tol, out_i, out_j)
        new, worst_in = _new_violations(ab, ad, bb, bd, y, z, scale, indptr, cols, out_i, out_j, nv)
        if new == 0 or rounds >= max_rounds:
            total = _matching_cost(ab, ad, bb, bd, mate_a, mate_b)
            gap = (np.sum(y) + np.sum(z) - (np.sum(da) + np.sum(db) - total)) / scale
            return mate_a, mate_b, (rounds if new == 0 else -1), max(worst_in, abs(gap))
        pi = np.concatenate((pi, out_i[:new]))
        pj = np.concatenate((pj, out_j[:new]))


@njit(cache=True)
def w2_squared_kernel(ab, ad, bb, bd, k, max_rounds):
    """Exact W2^2 (L-inf ground metric) between diagrams A = (ab, ad) and B = (bb, bd).

    Solves the matching on a candidate set (each point's k nearest points of the other
    diagram), then certifies optimality with the max-gain duals against ALL pairs;
    violated pairs are added and the problem re-solved, warm-started from the last duals,
    until none remain. Returns (w2^2, rounds, slack): slack, relative to the cost scale
    (the largest diagonal cost), is the larger of the worst violation on candidate pairs
    and the duality gap |sum y + sum z - gain of the matching|, so that a matching the
    solver got wrong cannot pass (with feasible duals and no gap it is optimal);
    rounds = -1 if max_rounds was exhausted. Both diagrams non-empty.
    """
    if len(ab) < len(bb):  # the solver needs the larger diagram as rows
        mate_b, mate_a, rounds, slack = _w2_squared_rounds(bb, bd, ab, ad, k, max_rounds)
    else:
        mate_a, mate_b, rounds, slack = _w2_squared_rounds(ab, ad, bb, bd, k, max_rounds)
    # summed in the order of A, then B, whichever diagram the solver took as rows
    return _matching_cost(ab, ad, bb, bd, mate_a, mate_b), rounds, slack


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
