"""twip_get_log: the firmware's per-tick log record (twip_log_t), filled by
name, is what the runner logs; the runner no longer copies twip_fw_t by byte
offset (which silently depended on the member order in twip.h)."""
import numpy as np
import pytest

from hil_sim import runner
from pytwip.firmware import Firmware, ffi, lib


def test_get_log_copies_the_named_fields():
    fw = Firmware()
    rec = ffi.new("twip_log_t *")
    raw = fw.raw
    # put distinct values in every member the record names
    raw.state.theta_rad, raw.state.x_m = 0.125, -1.5
    raw.ref.y_m, raw.ref.w_radps = 2.25, 0.375
    raw.ctrl_out.s1_radps, raw.ctrl_out.v_d_mps = -0.5, 0.75
    for i in range(4):
        raw.uwb.n_accepted[i], raw.uwb.n_rejected[i] = 10 + i, 20 + i
        raw.est.anchor[i].n_gated = 30 + i
    raw.est.n_range_accepted, raw.est.n_range_gated = 41, 42
    assert lib.twip_get_log(raw, rec) == lib.TWIP_OK
    assert rec.state.theta_rad == 0.125 and rec.state.x_m == -1.5
    assert rec.ref.y_m == 2.25 and rec.ref.w_radps == 0.375
    assert rec.ctrl.s1_radps == -0.5 and rec.ctrl.v_d_mps == 0.75
    assert list(rec.uwb_accepted) == [10, 11, 12, 13]
    assert list(rec.uwb_rejected) == [20, 21, 22, 23]
    assert list(rec.est_anchor_gated) == [30, 31, 32, 33]
    assert (rec.est_range_accepted, rec.est_range_gated) == (41, 42)
    assert lib.twip_get_log(ffi.NULL, rec) == lib.TWIP_ERR_NULL
    assert lib.twip_get_log(raw, ffi.NULL) == lib.TWIP_ERR_NULL


@pytest.mark.slow
def test_the_run_log_is_the_log_record():
    """The last logged tick of a run equals the firmware's state after it, read by name."""
    fws = []

    def factory(*a, **k):
        fws.append(Firmware(*a, **k))
        return fws[-1]

    r = runner.run_sil("circle", profile="realistic", link="none", duration_s=3.0, seed=1,
                       firmware_factory=factory)
    raw, L = fws[-1].raw, r.log
    assert L["est_theta_rad"][-1] == np.float32(raw.state.theta_rad)
    assert L["est_v_mps"][-1] == np.float32(raw.state.v_mps)
    assert L["ref_x_m"][-1] == np.float32(raw.ref.x_m)
    assert L["s2"][-1] == np.float32(raw.ctrl_out.s2_radps)
    assert L["w_d_radps"][-1] == np.float32(raw.ctrl_out.w_d_radps)
    assert L["fw_uwb_accepted"][-1] == sum(raw.uwb.n_accepted) > 0
    assert L["fw_range_accepted"][-1] == raw.est.n_range_accepted > 0
    assert L["fw_range_gated"][-1] == raw.est.n_range_gated
    # the counters are cumulative per tick, not a copy of the last tick only
    assert L["fw_uwb_accepted"][0] < L["fw_uwb_accepted"][-1]
