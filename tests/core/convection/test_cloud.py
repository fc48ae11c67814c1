"""The particle cloud as a value (mmsph_core.convection.cloud): moving it, regularising it
and asking it for an operator never change a cloud; the motion is the time loop's."""
from __future__ import annotations

import numpy as np
import pytest

from convection_models import particle_model
from mmsph_core.convection import Reset, Shift, initial_points
from mmsph_core.convection.cloud import Cloud, CloudCache, Mover, PhaseCache, SkinLists, Still
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material
from mmsph_core.convection.regularise import MomentFit
from mmsph_core.convection.shifting import Fickian
from mmsph_core.integrators import integrator
from mmsph_core.march import Steps, simulate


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


def test_asking_for_an_operator_moves_no_particle():
    run = particle_model("mado", initial_points(8, 0.1, 0), 100.0, radius=3 * 1.3 / 8, h=1.3 / 8, order=4)
    moved = Mover(Flow(100.0)).move(run.start, 1e-3)
    x0, x1 = run.start.x.copy(), moved.x.copy()
    M1, c1 = run.model.operator(moved)
    M0, c0 = run.model.operator(run.start)
    np.testing.assert_array_equal(run.start.x, x0)
    np.testing.assert_array_equal(moved.x, x1)
    assert (M0 != M1).nnz > 0  # the operators of two clouds
    assert run.model.operator(moved)[0] is M1  # the same cloud: the same operator, not a refit
    assert run.model.n_refits == 2


@pytest.mark.parametrize("make", [
    lambda r: Reset(every=1e-3, radius=r),
    lambda r: Shift(every=1e-3, radius=r, law=Fickian(h=1.3 / 8)),
])
def test_a_regulariser_maps_a_cloud_and_a_state_to_new_ones(make):
    """``apply(cloud, y) → (cloud′, y′)``: the input cloud and state are unchanged, the new
    cloud starts new trajectories at the time, carries the label on, and keeps the cache."""
    r = 3 * 1.3 / 8
    reg = make(r)
    reg.fit, reg.support, reg.mover = MomentFit(3, 4), r, Mover(Flow(100.0))
    label = Material("disk").initial(initial_points(8, 0.1, 0))
    c0 = Cloud.initial(initial_points(8, 0.1, 0), {"label": label})
    c1 = reg.mover.move(c0, 1e-3)
    y = np.concatenate([1 - c1.x[:, 1], np.zeros(64), -np.ones(64)])
    x_before, y_before = c1.x.copy(), y.copy()
    assert reg.due(c1) and not reg.due(c0)
    c2, y2, hist = reg.apply(c1, y)
    np.testing.assert_array_equal(c1.x, x_before)
    np.testing.assert_array_equal(y, y_before)
    assert c2 is not c1 and c2.t == c1.t and c2.t_start == c1.t and c2.start is c2.x and c2.cache is c1.cache
    assert c2.home is c0.home and "label" in c2.carried and hist is None
    assert not reg.due(c2)  # a fresh trajectory start
    np.testing.assert_allclose(y2[:64], 1 - c2.x[:, 1], atol=1e-9)  # T = 1 − z is carried exactly
    if isinstance(reg, Reset):
        np.testing.assert_array_equal(c2.x, c0.home)
    else:
        assert 0 < np.abs(c2.x - c1.x).max() <= 0.25 / 8 + 1e-12
        np.testing.assert_array_equal(c2.carried["label"], label)  # the particles keep theirs


def test_the_loop_moves_the_cloud_to_every_stage_time_in_the_order_asked():
    """Each step of the time loop moves the cloud to the integrator's stage times first,
    chaining one move after the other in the order the stages ask (ESDIRK4's stage times
    are not increasing: 0.5 before 0.332)."""
    run = particle_model("lsq", initial_points(6, 0.0, 0), 100.0, radius=3 * 1.3 / 6, h=1.3 / 6, order=3)
    seen = []

    class Spy(Mover):
        def move(self, cloud, t):
            seen.append((cloud.t, t))
            return super().move(cloud, t)

    course = type(run.course)(run.start, Spy(Flow(100.0)), None)
    st = integrator("esdirk4")
    simulate(run.model, st, Steps(1e-3), [1e-3], lambda w, y: None, course)
    c = st.c
    want = [0.0] + [c[i] * 1e-3 for i in range(1, len(c) - 1)] + [1e-3]
    assert seen == list(zip(want[:-1], want[1:]))


def test_skin_lists_are_rebuilt_only_past_half_the_skin():
    pts = initial_points(8, 0.0, 0)
    lists = SkinLists(skin=0.05)
    a = lists.lists(pts, 0.2)
    b = lists.lists(pts + 0.02, 0.2)  # moved less than skin / 2
    c = lists.lists(pts + 0.03, 0.2)  # moved more
    assert lists.n_builds == 2 and a.n_targets == b.n_targets == c.n_targets == 64
    assert SkinLists(0.0).lists(pts, 0.2) is None
