"""The factored predecessor index (built once per abstraction)."""

from __future__ import annotations

import numpy as np
from ._jit import njit

from .boxes import box_cells, pred_box  # noqa: F401


# ---------------------------------------------------------------- inverse
@njit(cache=True)
def build_inverse(counts, periodic, dep, cls_coords, off_lo, ext, valid):
    """Factored predecessors in the sub-grid of the dependent dimensions.

    Returns ``inv_ptr`` (n_class * nu + 1,) int64 and ``inv_k`` int32: the
    classes ``k`` whose box under ``u`` covers class ``q`` in every dependent
    dimension are ``inv_k[inv_ptr[q*nu+u]:inv_ptr[q*nu+u+1]]``.
    """
    n_class, nu, d = ext.shape
    nd = dep.shape[0]
    sub_counts = np.ones(max(nd, 1), dtype=np.int64)
    sub_per = np.zeros(max(nd, 1), dtype=np.int64)
    sub_strides = np.ones(max(nd, 1), dtype=np.int64)
    for a in range(nd):
        sub_counts[a] = counts[dep[a]]
        sub_per[a] = periodic[dep[a]]
    for a in range(nd - 2, -1, -1):
        sub_strides[a] = sub_strides[a + 1] * sub_counts[a + 1]
    cnt = np.zeros(n_class * nu + 1, dtype=np.int64)
    lo = np.zeros(max(nd, 1), dtype=np.int64)
    ex = np.ones(max(nd, 1), dtype=np.int64)
    maxv = 1
    for k in range(n_class):
        for u in range(nu):
            v = 1
            for a in range(nd):
                v *= ext[k, u, dep[a]]
            if v > maxv:
                maxv = v
    buf = np.empty(maxv, dtype=np.int64)
    for sweep in range(2):
        if sweep == 1:
            for t in range(1, cnt.shape[0]):
                cnt[t] += cnt[t - 1]
            inv_ptr = np.zeros(n_class * nu + 1, dtype=np.int64)
            inv_ptr[1:] = cnt[:-1]
            fill = inv_ptr[:-1].copy()
            inv_k = np.empty(cnt[-2] if cnt.shape[0] > 1 else 0, dtype=np.int32)
        for k in range(n_class):
            for u in range(nu):
                if not valid[k, u]:
                    continue
                bad = False
                for a in range(nd):
                    i = dep[a]
                    lo[a] = cls_coords[k, i] + off_lo[k, u, i]
                    ex[a] = ext[k, u, i]
                    if (not periodic[i]) and (lo[a] < 0 or lo[a] + ex[a] > counts[i]):
                        bad = True
                if bad:
                    continue
                if nd == 0:
                    m = 1
                    buf[0] = 0
                else:
                    m = box_cells(lo[:nd], ex[:nd], sub_counts[:nd], sub_per[:nd], sub_strides[:nd], buf)
                for t in range(m):
                    q = buf[t]
                    if sweep == 0:
                        cnt[q * nu + u] += 1
                    else:
                        inv_k[fill[q * nu + u]] = k
                        fill[q * nu + u] += 1
    return inv_ptr, inv_k


@njit(cache=True)
def build_inverse_deltas(counts, periodic, strides, dep_mask, cls_coords, off_lo, ext, inv_ptr,
                         inv_k):
    """Flat offsets ``x - y`` of the predecessors listed by each inverse entry.

    For entry ``e`` (class ``q``, input ``u``, class ``k``), the cells ``x``
    of class ``k`` whose box under ``u`` contains a cell ``y`` of class ``q``
    are ``y + delta[dptr[e]:dptr[e+1]]`` whenever ``y``'s indices lie in
    ``[ylo[e], yhi[e]]`` (no clipping at the border, no wrap); other cells
    take the general path (:func:`pred_box`).

    Returns ``dptr`` (n_entries + 1,) int64, ``delta`` int64, ``ylo``/``yhi``
    (n_entries, d) int64.
    """
    n_class, nu, d = ext.shape
    ne = inv_k.shape[0]
    dptr = np.zeros(ne + 1, dtype=np.int64)
    ylo = np.zeros((ne, d), dtype=np.int64)
    yhi = np.zeros((ne, d), dtype=np.int64)
    qs = np.empty(ne, dtype=np.int64)
    us = np.empty(ne, dtype=np.int64)
    for q in range(n_class):
        for u in range(nu):
            for e in range(inv_ptr[q * nu + u], inv_ptr[q * nu + u + 1]):
                qs[e] = q
                us[e] = u
    for e in range(ne):
        k = inv_k[e]
        u = us[e]
        v = 1
        for i in range(d):
            if dep_mask[i]:
                ylo[e, i] = 0
                yhi[e, i] = counts[i] - 1
            else:
                lo = ext[k, u, i]
                # y_i - off_hi >= 0 and y_i - off_lo <= n - 1
                ylo[e, i] = off_lo[k, u, i] + ext[k, u, i] - 1
                yhi[e, i] = counts[i] - 1 + off_lo[k, u, i]
                if ext[k, u, i] >= counts[i]:
                    ylo[e, i] = 1
                    yhi[e, i] = 0  # never: always the general path
                v *= lo
        dptr[e + 1] = dptr[e] + v
    delta = np.empty(dptr[ne], dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    ex = np.empty(d, dtype=np.int64)
    idx = np.zeros(d, dtype=np.int64)
    for e in range(ne):
        k = inv_k[e]
        u = us[e]
        q = qs[e]
        n = dptr[e + 1] - dptr[e]
        for i in range(d):
            if dep_mask[i]:
                lo[i] = cls_coords[k, i] - cls_coords[q, i]
                ex[i] = 1
            else:
                lo[i] = -(off_lo[k, u, i] + ext[k, u, i] - 1)
                ex[i] = ext[k, u, i]
            idx[i] = 0
        for t in range(n):
            f = 0
            for i in range(d):
                f += (lo[i] + idx[i]) * strides[i]
            delta[dptr[e] + t] = f
            i = d - 1
            while i >= 0:
                idx[i] += 1
                if idx[i] < ex[i]:
                    break
                idx[i] = 0
                i -= 1
    return dptr, delta, ylo, yhi
