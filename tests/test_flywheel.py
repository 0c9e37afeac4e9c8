"""Rocking subsystem: closed-form gyroscopic rotor, synchronous unbalance response, rigid limit."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close

import sgcmg_jax as sj

RPM = 2 * np.pi / 60


def _state_matrix(I_r, I_p, c, k, spin):
    """First-order form of Eq. 4 (x = [phi, psi, phi', psi']), written out by hand."""
    g = spin * I_p
    return np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [-k / I_r, 0, -c / I_r, -g / I_r],
            [0, -k / I_r, g / I_r, -c / I_r],
        ]
    )


@pytest.mark.parametrize("rpm", [0.0, 1000.0, 4500.0, 6000.0, 20000.0])
@pytest.mark.parametrize("k_phi", [1.75e4, 1.9e5])
def test_whirl_frequencies_equal_eigenvalues_of_the_rotor(rpm, k_phi):
    fw = sj.paper_params().flywheel
    ev = np.linalg.eigvals(_state_matrix(2.9e-3, 5.46e-3, 0.0, k_phi, rpm * RPM))
    freqs = np.sort(np.abs(ev.imag))[::2]  # each frequency appears as a +- pair
    back, fwd = sj.whirl_frequencies(fw, k_phi, rpm * RPM)
    assert_close(sorted([float(back), float(fwd)]), freqs, rtol=1e-10, what="whirl")


def test_whirl_branches_coincide_at_rest_and_split_with_speed():
    fw = sj.paper_params().flywheel
    back, fwd = sj.whirl_frequencies(fw, 1.9e5, 0.0)
    assert_close([back, fwd], [np.sqrt(1.9e5 / 2.9e-3)] * 2, rtol=1e-13)
    res = sj.campbell(sj.paper_params(), jnp.linspace(0, 6000, 7), stiffness="constant")
    split = np.asarray(res["forward_Hz"] - res["backward_Hz"])
    assert np.all(np.diff(split) > 0) and split[0] == pytest.approx(0, abs=1e-9)
    # the split equals I_p Omega / I_r exactly (in Hz: / 2 pi)
    assert_close(split, 5.46e-3 * np.linspace(0, 6000, 7) * RPM / 2.9e-3 / (2 * np.pi), rtol=1e-10, atol=1e-9)


def test_printed_eq25_differs_and_is_selectable():
    fw = sj.paper_params().flywheel
    b_c, f_c = sj.whirl_frequencies(fw, 1.9e5, 600.0)
    b_p, f_p = sj.whirl_frequencies(fw, 1.9e5, 600.0, form="printed")
    a = 600.0 * 5.46e-3 / (2 * 2.9e-3)
    assert_close([b_p, f_p], [np.sqrt(a * a + 1.9e5) - a, np.sqrt(a * a + 1.9e5) + a], rtol=1e-13)
    assert float(f_c) > 5 * float(f_p)


def test_decay_rates_match_eigenvalues_and_default_damping_gives_031s():
    """The default rocking damping is defined by Fig. 15b: slowest mode to 1 % in 0.31 s."""
    p = sj.paper_params()
    c = float(p.flywheel.c_rock)
    spin = 4500 * RPM
    ev = np.linalg.eigvals(_state_matrix(2.9e-3, 5.46e-3, c, 1.75e4, spin))
    slowest = -ev.real.max()
    assert np.log(100) / slowest == pytest.approx(0.31, rel=0.01)
    back, fwd = sj.whirl_decay_rates(p.flywheel, 1.75e4, spin)
    assert_close(sorted([float(back), float(fwd)]), sorted(set(np.round(-ev.real, 9))), rtol=1e-3)


def _rocking_only(k_phi, c_rock, rpm, ts, y0=None):
    """The normal model with the gimbal drive off: its rocking equations are Eq. 4 alone."""
    p = sj.set_params(sj.paper_params(), {"k_phi_normal": k_phi, "c_rock": c_rock})
    inp = sj.Inputs.constant(rpm, drive_voltage_V=0.0)
    tr = sj.simulate(p, inp, ts, y0=y0, model=sj.normal_model(), rtol=1e-11, atol=1e-11)
    return p, inp, tr


def test_synchronous_amplitude_closed_form_undamped():
    """Started on the synchronous orbit, the undamped rotor stays on it: A = U_d W^2/(k + (I_p - I_r) W^2)."""
    k, rpm = 2.2e4, 4000.0
    spin = rpm * RPM
    amp = 2e-6 * spin**2 / (k + (5.46e-3 - 2.9e-3) * spin**2)
    ts = np.linspace(0, 0.05, 101)
    y0 = sj.initial_state(phi=amp, dpsi=amp * spin)
    p, _, tr = _rocking_only(k, 0.0, rpm, ts, y0=y0)
    assert_close(tr.phi, amp * np.cos(spin * ts), atol=1e-9 * amp, what="phi")
    assert_close(tr.psi, amp * np.sin(spin * ts), atol=1e-9 * amp, what="psi")
    assert_close(sj.synchronous_amplitude(p.flywheel, k, spin), amp, rtol=1e-13)


def test_synchronous_amplitude_reached_from_rest_with_damping():
    """From rest, transients die out and |q| tends to T_u / |k + (I_p - I_r) W^2 + i c W|."""
    k, c, rpm = 5e4, 2.0, 5000.0
    spin = rpm * RPM
    ts = np.linspace(0.0, 0.2, 2001)
    _, _, tr = _rocking_only(k, c, rpm, ts)
    amp = 2e-6 * spin**2 / abs(k + (5.46e-3 - 2.9e-3) * spin**2 + 1j * c * spin)
    tail = np.hypot(np.asarray(tr.phi), np.asarray(tr.psi))[-200:]
    assert_close(tail, np.full_like(tail, amp), rtol=1e-6, what="|q|")


def test_rigid_limit_torque_tends_to_unbalance_torque():
    """k_phi -> infinity: the torque passed to the gimbal tends to U_d Omega^2 (rigid-wheel jitter)."""
    rpm = 4000.0
    spin = rpm * RPM
    t_u = 2e-6 * spin**2
    errors = []
    for k in (1e6, 1e7, 1e8):
        # start on the synchronous orbit so that no transient needs to decay
        amp = t_u / (k + (5.46e-3 - 2.9e-3) * spin**2)
        ts = np.linspace(0, 0.02, 201)
        p, inp, tr = _rocking_only(k, 0.0, rpm, ts, y0=sj.initial_state(phi=amp, dpsi=amp * spin))
        tz = np.asarray(sj.trajectory_outputs(tr, p, inp, sj.normal_model())["T_z"])
        basis = np.column_stack([np.cos(spin * ts), np.sin(spin * ts)])
        coef = np.linalg.lstsq(basis, tz, rcond=None)[0]
        errors.append(abs(np.hypot(*coef) / t_u - 1))
    assert errors[-1] < 1e-4
    assert errors[0] > errors[1] > errors[2]  # converges as 1/k
    assert errors[0] / errors[1] == pytest.approx(10, rel=0.05)


def test_steady_initial_state_starts_on_the_damped_orbit():
    """Started from steady_initial_state, the rocking shows no whirl transient: |q| is constant."""
    k, c, rpm = 5e4, 2.0, 5000.0
    p = sj.set_params(sj.paper_params(), {"k_phi_normal": k, "c_rock": c})
    inp = sj.Inputs.constant(rpm, drive_voltage_V=0.0)
    y0 = sj.steady_initial_state(p, inp, spin_angle=0.7, model=sj.normal_model())
    ts = np.linspace(0.0, 0.02, 201)
    tr = sj.simulate(p, inp, ts, y0=y0, model=sj.normal_model(), rtol=1e-11, atol=1e-11)
    spin = rpm * RPM
    amp = 2e-6 * spin**2 / abs(k + (5.46e-3 - 2.9e-3) * spin**2 + 1j * c * spin)
    assert_close(np.hypot(np.asarray(tr.phi), np.asarray(tr.psi)), np.full(ts.size, amp), rtol=1e-7, what="|q|")
