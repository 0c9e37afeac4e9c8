"""The trends the paper reports, as tests (Section IV-V): on the model, not on the paper's numbers."""

from __future__ import annotations

import numpy as np

import sgcmg_jax as sj

RPMS = np.array([3000.0, 4500.0, 6000.0])
TS = np.linspace(0.0, 0.3, 601)


def _figures(model):
    res = sj.sweep(sj.paper_params(), None, RPMS, ts=TS, t_stable=0.1, model=model, progress=False)
    assert res.ok.all(), res.describe_failures()
    return res.table


def test_fluctuation_grows_with_speed_and_coupling_matters_more_at_high_speed():
    coupled = _figures(sj.SGCMGModel())
    normal = _figures(sj.normal_model())
    amp_c = coupled["fluctuation_amplitude_deg_s"]
    amp_n = normal["fluctuation_amplitude_deg_s"]
    # Fig. 21b: the gimbal-rate fluctuation grows with the flywheel speed (both models)
    assert np.all(np.diff(amp_c) > 0) and np.all(np.diff(amp_n) > 0)
    # Fig. 21b: the coupled model departs from the normal one more at higher speed
    gap = np.abs(amp_c - amp_n)
    assert gap[-1] > gap[0]
    # Fig. 14: the mean stiffness of the coupled model grows with speed (the load of Eq. 10 does)
    assert np.all(np.diff(coupled["k_phi_mean_N_m_per_rad"]) > 0)


def test_whirl_branches_split_with_speed_coupled_stiffness():
    res = sj.campbell(sj.paper_params(), np.linspace(0, 6000, 13), np.radians(120.0))
    split = np.asarray(res["forward_Hz"] - res["backward_Hz"])
    assert np.all(np.diff(split) > 0)
    assert np.all(np.diff(np.asarray(res["forward_Hz"])) > 0)
