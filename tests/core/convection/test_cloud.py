"""The particle cloud as a value (mmsph_core.convection.cloud): frozen, moving gives a new cloud
and leaves the old one, a cyclic cloud repeats bit for bit, skin lists."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.cloud import Cloud, CloudCache, Mover, PhaseCache, SkinLists, Still
from mmsph_core.convection.flow import Flow


def test_a_cloud_is_frozen_and_its_carried_quantities_read_only():
    c = Cloud.initial(initial_points(4, 0.1, 0), {"label": np.ones(16)})
    with pytest.raises(AttributeError):
        c.t = 1.0
    with pytest.raises(TypeError):
        c.carried["label"] = np.zeros(16)
    assert c.start is c.x and c.home is c.x and c.phase == 0.0
    with pytest.raises(ValueError, match="shape \\(N, d\\)"):
        Cloud(np.zeros(5))


def test_moving_gives_a_new_cloud_on_the_same_trajectories_and_leaves_the_old_one():
    flow = Flow(100.0)
    c0 = Cloud.initial(initial_points(6, 0.2, 1))
    before = c0.x.copy()
    c1 = Mover(flow).move(c0, 0.002)
    np.testing.assert_array_equal(c0.x, before)  # the old cloud is as it was
    assert c1.t == 0.002 and c1.start is c0.start and c1.t_start == 0.0 and c1.cache is c0.cache
    np.testing.assert_allclose(c1.x, flow.advect(before, 0.0, 0.002)[0], rtol=0, atol=1e-15)
    assert Mover(flow).move(c1, 0.002) is c1  # nothing to do at its own time
    s = Still().move(c0, 0.5)
    assert s.x is c0.x and s.t == 0.5


def test_a_cyclic_cloud_advances_by_phase_times_and_repeats_bit_for_bit():
    """A cloud reset every cycle in a steady flow: the positions at a phase are those of the
    first cycle, bit for bit, and the second time they come from the cache's phases."""
    flow, every = Flow(100.0), 1e-3
    cache = CloudCache(PhaseCache(enabled=True), cyclic=True)
    c0 = Cloud.initial(initial_points(6, 0.0, 0), cache=cache)
    mover = Mover(flow)
    first = mover.move(mover.move(c0, 0.4e-3), 0.7e-3)
    later = c0.moved(c0.x, 5 * every).restarted(c0.x)  # reset onto its start at t = 5 every
    again = mover.move(mover.move(later, 5 * every + 0.4e-3), 5 * every + 0.7e-3)
    np.testing.assert_array_equal(first.x, again.x)
    seconds = mover.seconds
    mover.move(mover.move(later, 5 * every + 0.4e-3), 5 * every + 0.7e-3)
    assert mover.seconds - seconds < 0.5 * seconds  # found in the phases, not advected again


def test_skin_lists_are_rebuilt_only_past_half_the_skin():
    pts = initial_points(8, 0.0, 0)
    lists = SkinLists(skin=0.05)
    a = lists.lists(pts, 0.2)
    b = lists.lists(pts + 0.02, 0.2)  # moved less than skin / 2
    c = lists.lists(pts + 0.03, 0.2)  # moved more
    assert lists.n_builds == 2 and a.n_targets == b.n_targets == c.n_targets == 64
    assert SkinLists(0.0).lists(pts, 0.2) is None
