"""Deterministic convergence order of the (init, step) pair: velocity Verlet is second order.

A compressed 3 x 2 block of discs in a box (every contact pressed by 0.01 d, gravity on) keeps
its contact set for ten collision times; its end state at dt = t_c/20 .. t_c/160 is compared
with a run at t_c/640 (dem.validation.order_check).
"""

import numpy as np
import pytest

from clog.dem.validation import order_check

TOL = 0.3


@pytest.fixture(scope="module")
def reference():
    return order_check()  # k_n = 2e5, gamma_n = 50, mu = 0.5, spins on


def test_reference_contacts_are_second_order_in_dt(reference):
    r = reference
    assert not r["contacts_changed"] and r["n_contacts"] == 17
    assert r["contact_margin"] > 1e-3  # no contact came close to opening, no gap to closing
    assert not r["slid"] and 0.05 < r["friction_ratio"] < 1.0  # friction loaded, never capped
    assert r["order"] == pytest.approx(2.0, abs=TOL)
    assert r["order_velocity"] == pytest.approx(2.0, abs=TOL)
    err = np.array(r["error"])
    assert np.all(np.diff(np.log2(err)) < -1.6)  # each halving of dt cuts the error ~4x
    assert err[0] < 1e-4  # and the coarsest step is already accurate


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mu": 0.0, "rotation": False},  # normal springs and dashpots only
        {"gamma_n": 0.0},  # no damping: springs alone
        {"k_n": 1e7},  # stiff grains
        {"mu": 0.0, "k_n": 1e3},  # soft grains without friction
        {"k_n": 2e4},  # softer frictional grains
    ],
)
def test_other_contact_laws_are_second_order(kwargs):
    r = order_check(**kwargs)
    assert not r["contacts_changed"] and not r["slid"]
    assert r["order"] == pytest.approx(2.0, abs=TOL)
    assert r["order_velocity"] == pytest.approx(2.0, abs=TOL)


def test_soft_damped_frictional_contacts_are_second_order():
    # the shear advances along the midpoint tangent; along the end-of-step tangent the damped
    # block came to rest O(dt) off (order 1.08 here)
    r = order_check(k_n=1e3)
    assert not r["contacts_changed"] and not r["slid"] and r["friction_ratio"] > 0.05
    assert r["order"] == pytest.approx(2.0, abs=TOL)
    assert r["order_velocity"] == pytest.approx(2.0, abs=TOL)


def test_soft_frictional_contacts_without_damping_are_second_order():
    r = order_check(k_n=1e3, gamma_n=0.0)
    assert not r["contacts_changed"] and not r["slid"]
    assert r["order"] == pytest.approx(2.0, abs=TOL)


def test_initial_tangential_velocity_keeps_second_order():
    # init must not advance the shear: F(0) uses s(0) = 0 (as LAMMPS's setup); it once added
    # u(0) dt, which made every contact present at t = 0 first order
    r = order_check(v_pert=0.3)
    assert not r["contacts_changed"] and not r["slid"] and r["friction_ratio"] > 0.05
    assert r["order"] == pytest.approx(2.0, abs=TOL)
    assert r["order_velocity"] == pytest.approx(2.0, abs=TOL)


def test_order_check_refuses_bad_input():
    with pytest.raises(ValueError, match="fractions"):
        order_check(fractions=(20,))
    with pytest.raises(ValueError, match="x_pert"):
        order_check(x_pert=0.01)
    with pytest.raises(ValueError, match="refine"):
        order_check(refine=1)
