# SPDX-License-Identifier: LGPL-2.1-or-later
"""boundary.graded_lengths: nodes along an edge that follow a spacing profile; the nodes
a face beside it adds go where a bound (a graded plane's) is coarsest, and a curvature
profile is scaled."""
import numpy as np

from NagataWB.meshing.boundary import graded_lengths


def plane_grading(length=49.28, corner=0.17, grading=1.0, samples=33, bound=True):
    """A graded plane's profile along a long edge: fine at its ends, growing with the
    distance from them up to the edge's length (a bound on the spacing)."""
    s = np.linspace(0.0, length, samples)
    h = np.minimum(corner + grading * np.minimum(s, length - s), length)
    return (s, h, True) if bound else (s, h)


def profile_integral(profile):
    s, h = profile[:2]
    t = np.linspace(s[0], s[-1], 4097)
    return np.trapz(1.0 / np.interp(t, s, h), t)


def test_as_many_nodes_as_the_profile_asks_follow_it():
    length = 49.28
    profile = plane_grading(length)
    n = int(round(profile_integral(profile)))
    at = graded_lengths(length, n, profile)
    assert len(at) == n + 1 and at[0] == 0.0 and at[-1] == length
    steps = np.diff(at)
    assert np.all(steps > 0)
    # fine at the corners, coarse in the middle, as the profile is
    assert steps[0] < 0.5 and steps[n // 2] > 5 * steps[0]


def test_more_nodes_than_the_profile_asks_fill_its_coarse_middle_first():
    """157 nodes on a 49.28 edge (a cylinder of radius 1 beside it asks 0.31): the
    plane's fine corners are kept and no step is longer than the even spacing, where
    the profile scaled down all along left steps of 3.4 in the middle."""
    length = 49.28
    profile = plane_grading(length)
    n = 157
    steps = np.diff(graded_lengths(length, n, profile))
    assert len(steps) == n and np.all(steps > 0)
    assert steps.max() <= length / n * 1.01
    # the middle is even, the corners' grading kept finer
    middle = steps[n // 4: 3 * n // 4]
    assert middle.max() - middle.min() < 1e-3 * middle.mean()
    assert steps[0] < 0.9 * middle.mean() and steps[-1] < 0.9 * middle.mean()


def test_a_flat_profile_gives_even_nodes_for_any_count():
    length = 10.0
    profile = (np.array([0.0, length]), np.array([1.0, 1.0]))
    for n in (3, 10, 40):
        np.testing.assert_allclose(graded_lengths(length, n, profile), np.linspace(0.0, length, n + 1),
                                   atol=1e-9)


def test_a_curvature_profile_with_more_nodes_is_scaled_all_along():
    """A refined face asks its curvature grading finer everywhere: twice the nodes of
    such a profile halve every step."""
    length = 49.28
    profile = plane_grading(length, bound=False)
    n = int(round(profile_integral(profile)))
    once = np.diff(graded_lengths(length, n, profile))
    twice = np.diff(graded_lengths(length, 2 * n, profile))
    np.testing.assert_allclose(twice[0::2] + twice[1::2], once, rtol=0.02)
