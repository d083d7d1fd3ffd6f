"""Named parameters (issue 13): the position of each parameter is looked up by name, never written
as a number, and a vector is changed by name."""
import numpy as np
import pytest

from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.problem import theta_vector


def test_positions_are_the_order_of_the_names_and_of_theta_vector():
    th = theta_vector(25.0, 10.0, 0.6, 0.5, 1.0, 0.04, 0.9)
    for i, name in enumerate(mdl.PARAMETER_NAMES):
        assert getattr(mdl.P, name) == i
        assert mdl.unpack_parameters(th)[name] == th[i]
    assert th[mdl.P.holdup] == 10.0 and th[mdl.P.top_flux_coefficient] == 0.9


def test_with_parameters_replaces_by_name_on_a_copy():
    th = theta_vector(25.0, 10.0, 0.6, 0.5, 1.0)
    new = mdl.with_parameters(th, holdup=3.0, restitution=0.7)
    assert new[mdl.P.holdup] == 3.0 and new[mdl.P.restitution] == 0.7
    assert np.array_equal(np.delete(new, [1, 2]), np.delete(th, [1, 2])) and th[mdl.P.holdup] == 10.0
    with pytest.raises(KeyError, match="'hold' is not a parameter; the parameters are inclination_rad, holdup"):
        mdl.with_parameters(th, hold=1.0)
