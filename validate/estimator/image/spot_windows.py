"""The compiled measurement of spots in image windows, the one kernel both entry points of
:mod:`.spots` share (:func:`_measure_window`): the window's threshold, its connected components, each
judged by size, shape and saturation and centred by the PSF fit (:func:`.spot_fit.fit_gaussian`) or the
moment centroid; and its one caller, the loop over a frame's hot-tile groups or tracking's windows
(:func:`_measure_windows`)."""

from __future__ import annotations

import numpy as np

from ...compiled import kernel
from ..dense import median
from .spot_fit import fit_gaussian
from .spot_flags import (FLAG_BLENDED, FLAG_BLOOMED, FLAG_CLIPPED, FLAG_ELONGATED, FLAG_FIT_FAILED, FLAG_NOT_FOUND,
                         FLAG_SATURATED, FLAG_TOO_LARGE, FLAG_TOO_SMALL, FLAG_TRUNCATED)

BLOOM_ASPECT = 3.0        # saturated rows at least this many times the saturated columns ...
BLOOM_MIN_ROWS = 5        # ... and at least this many rows


# Columns of the kernel's output rows.
ROW_U, ROW_V, ROW_AREA, ROW_PEAK, ROW_INTENSITY, ROW_ELONGATION, ROW_FLAGS, ROW_BG, ROW_SU, ROW_SV = range(10)
N_ROW = 10


# The slots of the kernel's parameter vector (one array keeps the compiled signature short), by name.
(P_THRESHOLD_SIGMA, P_MIN_THRESHOLD, P_NOISE, P_MARGIN, P_SATURATION, P_MAX_SATURATED, P_MIN_AREA, P_MAX_AREA,
 P_MAX_ELONGATION, P_GAIN, P_READ_VAR, P_FIT, P_FIT_HALF, P_MAX_DIP, P_CLOSE_PAIR, P_BLACK, P_MAX_ASYMMETRY,
 P_MAX_COMPANION) = range(18)
N_PARAMETERS = 18


@kernel
def _scratch(n):
    return (np.empty(n), np.zeros(n, np.int32), np.zeros(n, np.int32), np.empty((n, 2), np.int64),
            np.empty((n, 2), np.int64), np.empty(n + 1, np.int64))


@kernel(inline="always")
def _ring(win, ring):
    """The border pixels of ``win`` (h, w) into ``ring`` (2 w + 2 (h - 2),)."""
    h, w = win.shape
    k = 0
    for x in range(w):
        ring[k] = win[0, x]
        ring[k + 1] = win[h - 1, x]
        k += 2
    for y in range(1, h - 1):
        ring[k] = win[y, 0]
        ring[k + 1] = win[y, w - 1]
        k += 2


@kernel(inline="always")
def _side_median(win, i, column, line):
    """The median of column (or row) ``i`` of ``win``, copied into ``line`` first: one median of contiguous
    values, whichever side (a column of the window is strided)."""
    n = win.shape[0] if column else win.shape[1]
    for k in range(n):
        line[k] = win[k, i] if column else win[i, k]
    return median(line[:n])


@kernel
def _measure_window(image, u0, v0, w, h, p, pu, pv, out, n_out, scratch):
    """Find and measure the spots of one window ``image[v0:v0+h, u0:u0+w]``; the one kernel
    behind both entry points.

    Background and noise come from the window's border ring (median and 1.4826 * MAD;
    ``noise`` > 0 overrides the noise); a window whose ring holds a non-finite pixel has none, and
    no spots. Pixels above ``bg + max(thr_sigma * noise, min_thr)`` form 8-connected components;
    with a predicted position ``(pu, pv)`` (window px; negative: none) only the component nearest
    to it is measured. Each component's centroid weighs
    ``pixel - bg`` over the component grown by ``margin`` px (without other components' pixels),
    and is then refined by the weighted PSF fit :func:`fit_gaussian` (``p[P_FIT]``), which also gives
    its standard uncertainty; a component with two maxima separated by a dip deeper than
    ``p[P_MAX_DIP]`` noise sigmas is a close pair (``FLAG_BLENDED``).
    Appends rows (columns ``ROW_*``, flags ``FLAG_*``) to ``out`` from row ``n_out`` on and
    returns the new row count. ``p`` is :func:`_params`; ``scratch`` is :func:`_scratch`
    of at least ``w * h`` pixels, reused between windows.
    """
    thr_sigma, min_thr, noise = p[P_THRESHOLD_SIGMA], p[P_MIN_THRESHOLD], p[P_NOISE]
    margin, sat = int(p[P_MARGIN]), p[P_SATURATION]
    winf, labels_f, near_f, stack, members, starts = scratch
    win = winf[:h * w].reshape((h, w))
    labels = labels_f[:h * w].reshape((h, w))
    near = near_f[:h * w].reshape((h, w))
    for y in range(h):
        for x in range(w):
            win[y, x] = image[v0 + y, u0 + x]
            labels[y, x] = 0
            near[y, x] = 0
    ring = np.empty(2 * w + 2 * (h - 2))
    _ring(win, ring)
    for k in range(ring.size):
        if not np.isfinite(ring[k]):         # no background to measure against
            return n_out
    bg = median(ring)
    line = np.empty(max(ring.size, h, w))        # the ring's deviations, a side of the window: for medians
    if noise <= 0.0:
        for k in range(ring.size):
            line[k] = abs(ring[k] - bg)
        noise = max(1.4826 * median(line[:ring.size]), 0.5)
    # uneven light (a ramp, a patch of sun): the background's slope across the window from the medians of its
    # four sides; where it moves the background by more than a noise sigma across the window, the window is
    # levelled (the plane removed about its centre) for the threshold, the components and the moments; the
    # fit, which models a plane background itself, and the saturation test see the pixels as they are
    sx = (_side_median(win, w - 1, True, line) - _side_median(win, 0, True, line)) / (w - 1)
    sy = (_side_median(win, h - 1, False, line) - _side_median(win, 0, False, line)) / (h - 1)
    lev = win
    if abs(sx) * (w - 1) + abs(sy) * (h - 1) > noise:
        lev = np.empty((h, w))
        for y in range(h):
            for x in range(w):
                lev[y, x] = win[y, x] - (sx * (x - 0.5 * (w - 1)) + sy * (y - 0.5 * (h - 1)))
        _ring(lev, ring)
        bg = median(ring)
    thr = bg + max(thr_sigma * noise, min_thr)

    starts[0] = 0
    n_comp = 0
    n_members = 0
    for y in range(h):
        for x in range(w):
            if lev[y, x] > thr and labels[y, x] == 0:
                n_comp += 1
                labels[y, x] = n_comp
                top = 0
                stack[0, 0] = y
                stack[0, 1] = x
                top = 1
                while top > 0:
                    top -= 1
                    cy, cx = stack[top, 0], stack[top, 1]
                    members[n_members, 0] = cy
                    members[n_members, 1] = cx
                    n_members += 1
                    for dy in range(-1, 2):
                        for dx in range(-1, 2):
                            ny, nx = cy + dy, cx + dx
                            if 0 <= ny < h and 0 <= nx < w and labels[ny, nx] == 0 and lev[ny, nx] > thr:
                                labels[ny, nx] = n_comp
                                stack[top, 0] = ny
                                stack[top, 1] = nx
                                top += 1
                starts[n_comp] = n_members
    if n_comp == 0:
        return n_out
    keep = -1
    if pu >= 0.0:
        best = np.inf
        for i in range(n_members):
            d = (members[i, 1] - pu) ** 2 + (members[i, 0] - pv) ** 2
            if d < best:
                best = d
                keep = labels[members[i, 0], members[i, 1]]
    gain, read_var, half = p[P_GAIN], p[P_READ_VAR], int(p[P_FIT_HALF])
    dip, close2, black = p[P_MAX_DIP], p[P_CLOSE_PAIR] ** 2, p[P_BLACK]
    # a background pixel's variance, as in the fit (:func:`fit_gaussian`)
    rvar = read_var + max(bg - black, 0.0) / gain if (read_var > 0 and gain > 0) else (
        read_var if read_var > 0 else noise * noise)
    fit_out = np.empty(8)
    sizes = np.empty(n_comp, np.int64)
    for k in range(n_comp):
        sizes[k] = starts[k + 1] - starts[k]
    # near[y, x] = the component whose grown support holds the pixel
    for c in range(1, n_comp + 1):
        if keep > 0 and c != keep:
            continue
        if n_out >= out.shape[0]:
            return n_out
        a, b = starts[c - 1], starts[c]
        edge = 0
        for i in range(a, b):
            for dy in range(-margin, margin + 1):
                for dx in range(-margin, margin + 1):
                    ny, nx = members[i, 0] + dy, members[i, 1] + dx
                    if 0 <= ny < h and 0 <= nx < w:
                        lab = labels[ny, nx]
                        if lab == 0 or lab == c:
                            near[ny, nx] = c
                            if ny == 0 or nx == 0 or ny == h - 1 or nx == w - 1:
                                edge = 1
                    else:
                        edge = 1
        m0 = 0.0
        mu = 0.0
        mv = 0.0
        y_lo, y_hi = h, -1
        x_lo, x_hi = w, -1
        for i in range(a, b):
            y_lo = min(y_lo, members[i, 0] - margin)
            y_hi = max(y_hi, members[i, 0] + margin)
            x_lo = min(x_lo, members[i, 1] - margin)
            x_hi = max(x_hi, members[i, 1] + margin)
        for y in range(max(y_lo, 0), min(y_hi + 1, h)):
            for x in range(max(x_lo, 0), min(x_hi + 1, w)):
                if near[y, x] == c:
                    val = lev[y, x] - bg
                    m0 += val
                    mu += val * x
                    mv += val * y
        if not m0 > 0.0:
            continue       # no light above the background left in the support (levelled noise): nothing to measure
        cu = mu / m0
        cv = mv / m0
        peak = -np.inf
        nsat = 0
        sy_lo, sy_hi, sx_lo, sx_hi = h, -1, w, -1
        wsum = 0.0
        suu = 0.0
        svv = 0.0
        suv = 0.0
        for i in range(a, b):
            y, x = members[i, 0], members[i, 1]
            val = lev[y, x]
            peak = max(peak, val)
            if win[y, x] >= sat:
                nsat += 1
                sy_lo, sy_hi = min(sy_lo, y), max(sy_hi, y)
                sx_lo, sx_hi = min(sx_lo, x), max(sx_hi, x)
            wv = max(val - bg, 0.0)
            wsum += wv
            suu += wv * (x - cu) ** 2
            svv += wv * (y - cv) ** 2
            suv += wv * (x - cu) * (y - cv)
        suu /= wsum
        svv /= wsum
        suv /= wsum
        # the moment centroid's standard uncertainty (pixel noise propagated), the fallback
        vu, vv = 0.0, 0.0
        for y in range(max(y_lo, 0), min(y_hi + 1, h)):
            for x in range(max(x_lo, 0), min(x_hi + 1, w)):
                if near[y, x] == c:
                    var = rvar + (max(lev[y, x] - bg, 0.0) / gain if gain > 0 else 0.0)
                    vu += var * (x - cu) ** 2
                    vv += var * (y - cv) ** 2
        su, sv = np.sqrt(vu) / m0, np.sqrt(vv) / m0
        # a close pair: another local maximum with a dip towards the brightest pixel
        blended = False
        yb, xb = members[a, 0], members[a, 1]
        for i in range(a, b):
            if lev[members[i, 0], members[i, 1]] > lev[yb, xb]:
                yb, xb = members[i, 0], members[i, 1]
        for i in range(a, b):
            y, x = members[i, 0], members[i, 1]
            val = lev[y, x]
            if (y == yb and x == xb) or win[y, x] >= sat:      # a clipped top is flat, not two maxima
                continue
            is_max = True
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    ny, nx = y + dy, x + dx
                    if (dy != 0 or dx != 0) and 0 <= ny < h and 0 <= nx < w and lev[ny, nx] > val:
                        is_max = False
            if not is_max:
                continue
            n_steps = 2 * max(abs(y - yb), abs(x - xb))
            saddle = val
            for k in range(1, n_steps):
                t = k / n_steps
                saddle = min(saddle, lev[int(np.rint(y + t * (yb - y))), int(np.rint(x + t * (xb - x)))])
            sigma_pix = np.sqrt(rvar + (max(val - bg, 0.0) / gain if gain > 0 else 0.0))
            if val - saddle > dip * sigma_pix:
                blended = True
                break
        fitted = False
        if p[P_FIT] > 0.0 and not blended:
            # the start's width: the support's second moments underestimate it (the support ends at the
            # threshold); a Gaussian's peak pixel holds about flux / (2 pi sigma^2) of it
            s0 = np.sqrt(max(0.5 * (suu + svv), m0 / (2.0 * np.pi * max(peak - bg, 1e-9)), 0.16))
            # the box reaches 3.5 sigma of the spot (at least 3, at most ``half`` px) around the pixel of its
            # centre; box and pixel are set again from the fitted centre and sigma until they agree, so that
            # whichever mode and start found the spot, the same pixels give the same centre
            box, px, py = min(max(3, int(np.ceil(3.5 * s0))), half), int(np.rint(cu)), int(np.rint(cv))
            su0, sv0 = cu, cv
            code = 0
            last_box, last_px, last_py = -1, -1, -1
            final = False
            for n_pass in range(4):
                code = fit_gaussian(win, labels, sizes, c, su0, sv0, px, py, s0, m0, bg, noise, gain, read_var,
                                     black, sat, box, close2, p[P_MIN_AREA], fit_out)
                if code != 1 or final or n_pass == 3:
                    break
                new_box = min(max(3, int(np.ceil(3.5 * fit_out[5]))), half)
                new_px, new_py = int(np.rint(fit_out[0])), int(np.rint(fit_out[1]))
                if new_box == box and new_px == px and new_py == py:
                    break
                if new_box == last_box and new_px == last_px and new_py == last_py:
                    # a centre or width on the edge between two boxes: the same one decides from any start
                    new_box, new_px, new_py = max(box, new_box), min(px, new_px), min(py, new_py)
                    if new_box == box and new_px == px and new_py == py:
                        break
                    final = True
                last_box, last_px, last_py = box, px, py
                box, px, py, su0, sv0, s0 = new_box, new_px, new_py, fit_out[0], fit_out[1], fit_out[5]
            blended = code == -1
            fitted = code == 1
            if fitted and gain > 0 and (fit_out[6] > p[P_MAX_ASYMMETRY] or fit_out[7] > p[P_MAX_COMPANION]):
                # a second source fitted into one: no single centre is right (tested only with the sensor's
                # gain stated: without it the shot noise of a bright spot's core is not in the pixel variances)
                blended = True
            if fitted:
                inflate = np.sqrt(max(fit_out[4], 1.0))     # a PSF the Gaussian does not describe
                cu, cv, su, sv = fit_out[0], fit_out[1], fit_out[2] * inflate, fit_out[3] * inflate
        tr = suu + svv
        disc = np.sqrt(max(tr * tr / 4.0 - (suu * svv - suv * suv), 0.0))
        l2 = max(tr / 2.0 - disc, 1e-12)
        area = b - a
        elong = np.sqrt((tr / 2.0 + disc) / l2)
        flags = 0
        if nsat > p[P_MAX_SATURATED]:
            flags |= FLAG_SATURATED
            rows, cols = sy_hi - sy_lo + 1, sx_hi - sx_lo + 1
            if rows >= BLOOM_MIN_ROWS and rows >= BLOOM_ASPECT * cols:
                flags |= FLAG_BLOOMED
        elif nsat > 0:
            flags |= FLAG_CLIPPED
        if area < p[P_MIN_AREA]:
            flags |= FLAG_TOO_SMALL
        if area > p[P_MAX_AREA]:
            flags |= FLAG_TOO_LARGE
        if area >= 2 and elong > p[P_MAX_ELONGATION]:
            flags |= FLAG_ELONGATED
        if edge:
            flags |= FLAG_TRUNCATED
        if blended:
            flags |= FLAG_BLENDED
        if p[P_FIT] > 0.0 and not fitted and not blended:
            flags |= FLAG_FIT_FAILED
        out[n_out, ROW_SU] = su
        out[n_out, ROW_SV] = sv
        out[n_out, ROW_U] = u0 + cu
        out[n_out, ROW_V] = v0 + cv
        out[n_out, ROW_AREA] = area
        out[n_out, ROW_PEAK] = peak - bg
        out[n_out, ROW_INTENSITY] = m0
        out[n_out, ROW_ELONGATION] = elong
        out[n_out, ROW_FLAGS] = flags
        out[n_out, ROW_BG] = bg
        n_out += 1
    return n_out


@kernel
def _measure_windows(image, boxes, noise, predicted, p, groups, tiles, T, out):
    """Measure the spots of each window ``boxes[k] = (u0, v0, w, h)`` (px; ``w = 0``: none) with the
    background noise ``noise[k]`` (DN; <= 0: the window's own) and the predicted position ``predicted[k]``
    (window px; negative: none), into ``out``; returns the row count. The one caller of
    :func:`_measure_window` (numba optimises a callee again inside each caller).

    With ``groups`` (one row per window: its group of hot tiles ``(x, y, w, h)`` in tiles of ``T`` px;
    ``tiles`` (rows, cols) the group of each tile, 1-based, 0 where none), a spot belongs to the group that
    owns the tile of its centre (the windows of two groups may overlap, and each measures the other's spots
    there too); a centre on a tile of no group, to the first group whose box holds it. With ``groups`` of
    no rows (tracking's windows), each window gives exactly one row, ``FLAG_NOT_FOUND`` where it holds no
    spot."""
    q = p.copy()
    side = 1
    for k in range(boxes.shape[0]):
        side = max(side, boxes[k, 2] * boxes[k, 3])
    scratch = _scratch(side)
    one_each = groups.shape[0] == 0
    n = np.int64(0)
    for g in range(boxes.shape[0]):
        n_before = n
        if boxes[g, 2] > 0:
            q[P_NOISE] = noise[g]
            n = _measure_window(image, boxes[g, 0], boxes[g, 1], boxes[g, 2], boxes[g, 3], q, predicted[g, 0],
                                predicted[g, 1], out, n, scratch)
        if one_each:
            if n == n_before:
                for j in range(N_ROW):
                    out[n, j] = np.nan
                out[n, ROW_AREA] = 0.0
                out[n, ROW_FLAGS] = FLAG_NOT_FOUND
            n = n_before + 1
            continue
        tx, ty, tw, th = groups[g, 0], groups[g, 1], groups[g, 2], groups[g, 3]
        k = n_before
        for r in range(n_before, n):
            u, v = out[r, ROW_U], out[r, ROW_V]
            if tx * T - 0.5 <= u < (tx + tw) * T - 0.5 and ty * T - 0.5 <= v < (ty + th) * T - 0.5:
                owner = tiles[min(int((v + 0.5) // T), tiles.shape[0] - 1),
                              min(int((u + 0.5) // T), tiles.shape[1] - 1)]
                if owner == 0:                   # no group's tile: the first box that holds it
                    for o in range(groups.shape[0]):
                        ox, oy, ow, oh = groups[o, 0], groups[o, 1], groups[o, 2], groups[o, 3]
                        if ox * T - 0.5 <= u < (ox + ow) * T - 0.5 and oy * T - 0.5 <= v < (oy + oh) * T - 0.5:
                            owner = o + 1
                            break
                if owner != g + 1:
                    continue
                if k != r:
                    for j in range(N_ROW):
                        out[k, j] = out[r, j]
                k += 1
        n = k
    return n
