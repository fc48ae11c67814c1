"""Neighbour search (mmsph_core.neighbors): the lists against brute force with mirror images,
k-nearest lists against the ball query, points outside the box refused."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import Box, Mirror, find_neighbors, fit, jitter, lattice

from support.clouds import cloud


def test_neighbor_search_matches_brute_force_with_images():
    pts, dx = cloud(9, 2)
    r = 2.5 * dx
    nb = find_neighbors(pts, radius=r, box=Box.unit(2), mirror=True)
    images = [pts]
    for sx in (None, 0, 1):
        for sy in (None, 0, 1):
            if sx is None and sy is None:
                continue
            q = pts.copy()
            if sx is not None:
                q[:, 0] = 2 * sx - q[:, 0]
            if sy is not None:
                q[:, 1] = 2 * sy - q[:, 1]
            images.append(q)
    allp = np.concatenate(images)
    for i in (0, 4, 40, 80):
        d = np.linalg.norm(allp - pts[i], axis=1)
        expect = int(np.count_nonzero((d < r) & (d > 0)))
        assert nb.counts()[i] == expect
    # k-nearest
    nbk = find_neighbors(pts, k=6)
    assert np.all(nbk.counts() >= 6)


def test_points_outside_the_box_are_refused_with_mirror_images():
    from mmsph_core.convection.problem import BOX, PARITY_T
    p = jitter(lattice(8, 2), 0.2, 1 / 8, np.random.default_rng(0))
    p[3] = [1.2, 0.5]
    with pytest.raises(ValueError, match="1 sources lie outside the box.*point 3"):
        fit(p, ["lap"], 3, neighbors=0.4, boundary=Mirror(BOX, PARITY_T))
    fit(p, ["lap"], 3, neighbors=0.4)  # no walls, no images: allowed


@pytest.mark.parametrize("noise", [0.0, 0.2])  # the lattice has many ties at the k-th distance
def test_knn_lists_equal_the_ball_query_at_the_same_radius(noise):
    pts = jitter(lattice(20, 2), noise, 1 / 20, np.random.default_rng(1)) if noise else lattice(20, 2)
    for k in (6, 27):
        nb = find_neighbors(pts, k=k)
        ref = find_neighbors(pts, radius=nb.radius)  # the general (ball query) path
        np.testing.assert_array_equal(nb.indptr, ref.indptr)
        np.testing.assert_array_equal(nb.indices, ref.indices)
        np.testing.assert_allclose(nb.offsets, ref.offsets, rtol=0, atol=1e-15)
        assert nb.counts().min() >= k


def test_knn_lists_with_more_ties_than_spare_slots():
    # a jittered cloud with a few exact ties planted at the k-th distance of point 0
    from mmsph_core.neighbors import _knn_lists
    from scipy.spatial import cKDTree
    pts = jitter(lattice(30, 2), 0.2, 1 / 30, np.random.default_rng(4))
    d = np.linalg.norm(pts - pts[0], axis=1)
    order = np.argsort(d)
    r = d[order[5]]  # the 6th nearest counting the point itself: the radius of k = 5 (kk = 6)
    ang = np.linspace(0.1, 1.4, 5)
    pts[order[40:45]] = pts[0] + r * np.c_[np.cos(ang), np.sin(ang)]  # 5 more at the same distance
    nb = _knn_lists(pts, pts, cKDTree(pts), 6, True, np.arange(len(pts)), spare=2)
    ref = find_neighbors(pts, radius=nb.radius)
    np.testing.assert_array_equal(nb.indptr, ref.indptr)
    np.testing.assert_array_equal(nb.indices, ref.indices)
    assert nb.counts()[0] >= 10


@pytest.mark.parametrize("mirror", [False, True])
def test_many_targets_at_one_radius_get_the_lists_of_a_ball_query(mirror):
    """Many other targets at one radius (a fine lattice classified against a coarse cloud)
    are paired with the sources only, in source order: the lists equal those of the
    general path (a radius that differs in the last bit sends the search there), with the
    sources' images across the walls or without."""
    src = jitter(lattice(8, 2), 0.2, 1 / 8, np.random.default_rng(2))
    tgt = lattice(40, 2)
    r = 0.3  # ~2.4 spacings of the sources, 12 of the targets: most pairs are of targets
    box = Box.unit(2) if mirror else None
    nb = find_neighbors(src, tgt, radius=r, box=box, mirror=mirror)
    radii = np.full(len(tgt), r)
    radii[0] = np.nextafter(r, 1.0)
    ref = find_neighbors(src, tgt, radius=radii, box=box, mirror=mirror)
    np.testing.assert_array_equal(nb.indptr, ref.indptr)
    np.testing.assert_array_equal(nb.indices, ref.indices)
    np.testing.assert_array_equal(nb.flips, ref.flips)
    np.testing.assert_allclose(nb.offsets, ref.offsets, rtol=0, atol=1e-15)
    d = np.linalg.norm(tgt[:, None, :] - src[None, :, :], axis=2)
    if not mirror:
        np.testing.assert_array_equal(nb.counts(), np.count_nonzero(d < r, axis=1))
