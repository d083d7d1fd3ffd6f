"""The warm-start planner (kinetic_bvp.studies.planner): each strategy's order and choice of start
on inputs where the answer can be written down by hand."""
import math

import numpy as np
import pytest

from kinetic_bvp.studies import planner


def _case(incl, hold, e=0.6):
    return {"scene": "incline", "inclination_deg": incl, "holdup": hold, "restitution": e,
            "model": {}, "numerics": {}}


def _theta(c):
    return [math.radians(c["inclination_deg"]), c["holdup"], c["restitution"]]


def test_chains_start_nearest_the_start_holdup_go_up_then_down_and_sort_by_inclination():
    cases = [_case(25, 4), _case(22, 12), _case(25, 9), _case(22, 2), _case(25, 20), _case(22, 10),
             _case(25, 10.5), _case(22, 30, e=0.7)]
    chains = planner.holdup_chains(cases, _theta, start_holdup=10.0)
    # the material e = 0.6 first (family key), 22 deg before 25 deg; e = 0.7 is a family of its own
    assert [(up, down) for _, up, down in chains] == [([5, 1], [3]), ([6, 4], [2, 0]), ([7], [])]
    assert chains[0][0] == chains[1][0] != chains[2][0]


def test_chain_start_in_log_holdup():
    # from 10: |log(20/10)| = 0.69 < |log(4.5/10)| = 0.80, so the chain starts at 20, where the
    # linear distance (10 against 5.5) would start it at 4.5
    cases = [_case(22, 4.5), _case(22, 20)]
    (_, up, down), = planner.holdup_chains(cases, _theta, start_holdup=10.0)
    assert up == [1] and down == [0]


def test_nearest_tree_takes_the_nearest_point_to_any_taken_one_as_its_parent():
    x = [0.0, 10.0, 1.0, 4.0, 11.5]
    order = planner.nearest_tree(len(x), lambda i, j: abs(x[i] - x[j]), first=0)
    assert order == [(0, None), (2, 0), (3, 2), (1, 3), (4, 1)]


def test_nearest_tour_is_greedy_from_the_start_point():
    X = np.array([[5.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 3.0]])
    assert planner.nearest_tour(X, np.array([0.0, 0.0])) == [1, 2, 0, 3]
    assert planner.nearest_tour(np.zeros((0, 2)), np.zeros(2)) == []


def test_nearest_within_the_radius_only():
    done = [np.array([0.0, 0.0]), np.array([1.0, 1.0])]
    assert planner.nearest_within(np.array([0.9, 0.8]), done, 0.5) == (1, pytest.approx(math.hypot(0.1, 0.2)))
    k, d = planner.nearest_within(np.array([3.0, 3.0]), done, 0.5)
    assert k is None and d == pytest.approx(math.hypot(2.0, 2.0))
    assert planner.nearest_within(np.array([0.0, 0.0]), done, 0.0)[0] is None       # radius 0: always cold
    assert planner.nearest_within(np.array([0.0, 0.0]), [], 1.0)[0] is None


def test_flood_goes_outward_from_the_seed_and_neighbours_stay_on_the_grid():
    order = planner.flood_order((3, 2), (1, 0))
    assert order[0] == (1, 0) and set(order[1:4]) == {(0, 0), (2, 0), (1, 1)} and len(order) == 6
    d = [abs(i - 1) + abs(j) for i, j in order]
    assert d == sorted(d)
    assert planner.grid_neighbours(0, 0, (3, 2)) == [(1, 0), (0, 1)]
    assert planner.grid_neighbours(1, 1, (3, 2)) == [(0, 1), (2, 1), (1, 0)]
