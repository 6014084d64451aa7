"""What the tests share: the repository's paths, subprocesses that import the
pytwip under test, the cffi factories of the firmware's modules, the hand-fed
firmware (raw MPU-6050 bursts and UWB ranges, no I2C start-up), the pymavlink
ground station of the link tests, and a synthetic closed-loop log.

Test files import it by name (``from twiptest import ...``): tests/conftest.py
puts this folder on ``sys.path``, so it is found from every subfolder and under
any import mode. Fixtures built on it are in tests/conftest.py. Nothing here is
collected (the name does not start with ``test_``)."""
import math
import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

import pytwip
from pytwip import mavlink_dialect as md
from pytwip import metrics
from pytwip._twip import ffi, lib
from pytwip.firmware import Firmware

#: the realistic world as it was before issue 15's last commit made the hard defaults
#: the realistic ones (sensor overrides): the ideal torque actuator (motor.model 0)
#: and no Gauss-Markov UWB bias, IMU vibration or mount misalignment. Tests whose
#: performance bounds were measured in that world pin it (hil_sim/world.py has the
#: defaults; docs/model.md §5.12, §5.13).
PRE_HARD_DEFAULTS_WORLD = {"motor.model": 0, "uwb.gm_sigma_m": 0.0,
                           "imu.vib_accel_mg_per_radps": 0.0,
                           "imu.vib_gyro_dps_per_radps": 0.0,
                           "imu.misalign_sigma_deg": 0.0}

# ---- paths and subprocesses -------------------------------------------------------

#: the repository checkout the tests run from (tests/ is not installed)
ROOT = Path(__file__).resolve().parents[1]
#: where the pytwip under test lives: this tree after an in-place build, or
#: site-packages after ``pip install .``; what a subprocess must import
PKG_ROOT = Path(pytwip.__file__).resolve().parents[1]


def pkg_env(**extra):
    """The environment of a subprocess that imports the pytwip under test:
    PKG_ROOT first on PYTHONPATH (before whatever PYTHONPATH already holds).
    Give the subprocess a ``cwd`` off the checkout (tmp_path, or PKG_ROOT):
    ``python -c`` and ``python -m`` put the current folder first on sys.path,
    so a run from the checkout would import its uncompiled source tree."""
    env = dict(os.environ, **extra)
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = str(PKG_ROOT) + (os.pathsep + old if old else "")
    return env


def run_pytwip(*argv, cwd, env=None, timeout=120, **kw):
    """``python -m pytwip.cli ARGV`` in ``cwd`` with pkg_env(), output captured as text."""
    kw.setdefault("capture_output", "stdout" not in kw and "stderr" not in kw)
    return subprocess.run([sys.executable, "-m", "pytwip.cli", *argv], cwd=cwd,
                          env=pkg_env() if env is None else env, text=True, timeout=timeout, **kw)


def free_port() -> int:
    """A loopback TCP port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---- the firmware's modules through cffi ------------------------------------------

def module_cfg(name, **over):
    """``twip_<name>_cfg_t`` from ``twip_<name>_cfg_default`` with fields
    overridden (``"a.b"`` sets field b of sub-struct a)."""
    cfg = ffi.new(f"twip_{name}_cfg_t *", getattr(lib, f"twip_{name}_cfg_default"))
    for k, v in over.items():
        if "." in k:
            a, b = k.split(".")
            setattr(getattr(cfg, a), b, v)
        else:
            setattr(cfg, k, v)
    return cfg


def make_module(name, **over):
    """A ``twip_<name>_t`` initialised by ``twip_<name>_init`` from
    module_cfg(name, **over); the init must succeed."""
    ctx = ffi.new(f"twip_{name}_t *")
    assert getattr(lib, f"twip_{name}_init")(ctx, module_cfg(name, **over)) == lib.TWIP_OK
    return ctx


def snapshot(ctx):
    """The bytes of a cffi struct (for "a refused call changes nothing")."""
    return bytes(ffi.buffer(ctx))


def cstruct(ctype, **fields):
    """A new zeroed ``ctype`` (e.g. "twip_state_t") with the given fields set."""
    s = ffi.new(f"{ctype} *")
    for k, v in fields.items():
        setattr(s, k, v)
    return s


def outer_lag_scale(ctrl: str = "2S-B") -> float:
    """How much slower the along-track error of ``ctrl``'s outer loop decays than D's
    at the firmware's defaults: D's lambda2 over the law's own (1 for -D). B runs a
    smaller lambda2 to leave its backstepping coupling room in the cascade constraint
    (docs/model.md §2.3); a first-order error decaying at rate lambda2 takes this
    factor longer to settle and lags a moving reference by this factor more. Bounds
    set on D's closed loop scale by it for B."""
    fw = Firmware()
    if ctrl.endswith("-D"):
        return 1.0
    return fw.get_param("CTRL_D_L2") / fw.get_param("CTRL_L2")


def control_cfg(**over):
    """The controller's ``twip_control_cfg_t`` (module_cfg("control", ...))."""
    return module_cfg("control", **over)


def state(**kw):
    """A ``twip_state_t`` (the estimate the controller gets)."""
    return cstruct("twip_state_t", **kw)


def ref(**kw):
    """A ``twip_ref_t`` (the trajectory's reference)."""
    return cstruct("twip_ref_t", **kw)


#: the C library functions the firmware core may call (no heap, no stdio);
#: tests/firmware/test_symbols.py and the link-less build of test_link.py
ALLOWED_UNDEFINED = {"sinf", "cosf", "tanf", "atan2f", "atanf", "asinf", "acosf", "sqrtf", "fabsf",
                     "tanhf", "coshf", "sinhf", "sincosf", "expf", "logf", "powf", "floorf", "ceilf", "fmodf", "roundf", "lroundf",
                     "fminf", "fmaxf", "copysignf", "hypotf", "memcpy", "memset", "memmove", "memcmp",
                     "strncmp", "strlen", "__stack_chk_fail", "_GLOBAL_OFFSET_TABLE_"}

# ---- the plant model in double precision (docs/model.md §1.3) ---------------------

# Table 1 in double precision, for independent reference computations.
M, MW, R, L, JW, JT, JD, D, G = 2.0, 0.03, 0.04, 0.1, 3.17e-5, 0.003, 0.002, 0.17, 9.8
P_ = M * L * L + JT
Q_ = M + 2 * MW + 2 * JW / R ** 2
ALPHA = D * D * (2 * MW + JW / R ** 2) + JD


def ref_terms(th, thd, w):
    """docs/model.md §1.3 explicit form, written out independently in double."""
    s, c = math.sin(th), math.cos(th)
    s2 = math.sin(2 * th)
    iw = ALPHA + M * L * L * s * s
    beta = P_ * Q_ - M * M * L * L * c * c
    f1 = -M * L * L * s2 * thd * w / iw
    f2 = (-M * M * G * L * L * s2 - M * M * L ** 3 * s2 * c * w * w
          + 2 * P_ * M * L * s * thd * thd) / (2 * beta)
    f3 = (-M * M * L * L * s2 * thd * thd + Q_ * M * L * L * s2 * w * w
          + 2 * Q_ * M * G * L * s) / (2 * beta)
    g1 = D / (R * iw)
    g2 = (P_ + M * L * R * c) / (beta * R)
    g3 = -(Q_ * R + M * L * c) / (beta * R)
    return f1, f2, f3, g1, g2, g3


# ---- the hand-fed firmware --------------------------------------------------------

G0 = 9.80665
ACC_LSB_PER_G = 8192.0      # default ACCEL_FS_SEL = 1 (±4 g)
GYRO_LSB_PER_DPS = 65.5     # default FS_SEL = 1 (±500 °/s)
ANCHORS = [(6, 6, 2.0), (-6, 6, 2.5), (-6, -6, 2.0), (6, -6, 2.5)]


class BareFirmware(Firmware):
    """The firmware fed hand-made bursts like a board that configured the
    MPU-6050 itself: no start-up over I2C, so IMU_BOOT_REQ = 0 whatever its
    default (the start-up and calibration are tests/firmware/test_imuboot.py's)."""

    def __init__(self, params=None):
        super().__init__({"IMU_BOOT_REQ": 0, **(params or {})})


def burst(acc_mps2=(0.0, 0.0, G0), gyro_radps=(0.0, 0.0, 0.0), temp_c=25.0):
    """A raw 14-byte MPU-6050 burst at the default full-scale ranges."""
    def i16(v):
        return max(-32768, min(32767, int(round(v))))
    a = [i16(x / G0 * ACC_LSB_PER_G) for x in acc_mps2]
    g = [i16(math.degrees(x) * GYRO_LSB_PER_DPS) for x in gyro_radps]
    t = i16((temp_c - 36.53) * 340.0)
    return struct.pack(">7h", a[0], a[1], a[2], t, g[0], g[1], g[2])


def tilted(theta):
    """The burst of a vehicle standing still at tilt theta."""
    return burst(acc_mps2=(-G0 * math.sin(theta), 0.0, G0 * math.cos(theta)))


def uwb_ranges(inp, k, pos=(0.0, 0.0, 0.19), every=20):
    """Tick k's UWB inputs: every `every` ticks the exact ranges from ANCHORS
    to `pos`, all four new; none otherwise."""
    if k % every == 0:
        for i, a in enumerate(ANCHORS):
            inp.uwb_range_m[i] = math.dist(pos, a)
        inp.uwb_new_mask = 0xF
    else:
        inp.uwb_new_mask = 0


def feed(fw, imu=None, ticks=1, imu_ok=1, pos=(0.0, 0.0, 0.19), uwb_every=20):
    """Steps fw `ticks` times with the burst `imu` (upright by default) and,
    every `uwb_every` ticks, the exact ranges from ANCHORS to `pos`."""
    inp = fw.inputs
    for _ in range(ticks):
        k = getattr(fw, "_k", 0)
        inp.tick = k
        inp.imu_ok = imu_ok
        fw.set_imu_burst(imu if imu is not None else tilted(0.0))
        uwb_ranges(inp, k, pos, uwb_every)
        fw.step()
        fw._k = k + 1
    return fw.outputs


def hold_upright(fw, ticks=100):
    return feed(fw, tilted(0.0), ticks)


# ---- the ground station of the link tests -----------------------------------------

def split_frames(data: bytes):
    """Cut a TX byte stream into frames by the MAVLink 2 header alone; asserts
    it is made of whole unsigned v2 frames only."""
    frames, i = [], 0
    while i < len(data):
        assert data[i] == 0xFD, f"not a MAVLink 2 frame start at {i}: {data[i]:#x}"
        assert i + 12 <= len(data), "truncated frame"
        n = data[i + 1]
        assert data[i + 2] == 0, "firmware frames carry no incompat flags"
        frames.append(data[i:i + 12 + n])
        i += 12 + n
    assert i == len(data), "partial frame at the end of a drain"
    return frames


class Gcs:
    """A pymavlink ground station: encodes what it sends, decodes what it gets."""

    def __init__(self, fw: Firmware, sysid=255, compid=190):
        self.fw = fw
        self.tx = md.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = md.MAVLink(None)
        self.rx.robust_parsing = True
        self.msgs = []

    def send(self, msg):
        data = msg.pack(self.tx)
        assert self.fw.link_rx(data) == len(data)
        return data

    def heartbeat(self):
        return self.send(self.tx.heartbeat_encode(md.MAV_TYPE_GCS, md.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  md.MAV_STATE_ACTIVE))

    def command(self, cmd, *params, target=(1, 1)):
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(self.tx.command_long_encode(target[0], target[1], cmd, 0, *p))

    def poll(self):
        """Drain the firmware's TX queue and decode it; returns the new messages."""
        data = self.fw.link_tx(1 << 16)
        split_frames(data)
        new = self.rx.parse_buffer(data) or []
        for m in new:
            assert m.get_type() != "BAD_DATA", m
            assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        self.msgs.extend(new)
        return new

    def of(self, kind, msgs=None):
        return [m for m in (self.msgs if msgs is None else msgs) if m.get_type() == kind]


def rx_pending(fw):
    st = fw.link_stats()
    return st["rx_bytes"] - st["rx_parsed_bytes"]


def tick(fw, gcs=None, n=1, imu=None, drain=True):
    """n control ticks, then (drain) more until the RX ring is empty: the
    firmware finishes at most LINK_RX_FRAMES frames per tick, so frames sent
    together may take a few ticks (a flood bound, docs/target.md)."""
    out = []
    k = 0
    while k < n or (drain and rx_pending(fw) > 0 and k < n + 4096):
        feed(fw, imu if imu is not None else tilted(0.0), 1)
        if gcs is not None:
            out.extend(gcs.poll())
        k += 1
    return out


def acks(msgs, cmd):
    return [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd]


# ---- a synthetic closed-loop log --------------------------------------------------

def closed_loop_log(t_end=20.0, dt=0.01, lam=(1.0, 1.0, 20.0, 5.0), t_pre=0.5,
                    diverge_at=None):
    """Kinematic unicycle on the circle of docs/model.md §3 driven by the D outer law
    (docs/model.md §2.2), with a decaying synthetic tilt; enough to exercise the plots."""
    _, l2, l3, l4 = lam
    w_r, v_r = 0.5, 0.5
    n_pre = int(round(t_pre / dt))
    n = int(round(t_end / dt)) + 1
    t = np.concatenate([-dt * np.arange(n_pre, 0, -1), dt * np.arange(n)])
    N = t.size
    cols = {k: np.zeros(N) for k in metrics.LOG_COLUMNS}
    cols["t_s"] = t
    x, y, d = 1.3, -0.3, 2 * math.pi / 3
    rng = np.random.default_rng(0)
    for i, ti in enumerate(t):
        tp = max(ti, 0.0)
        xr, yr, dr = math.cos(w_r * tp), math.sin(w_r * tp), w_r * tp + math.pi / 2
        ex, ey, ed = metrics.kanayama_errors(x, y, d, xr, yr, dr)
        if ti < 0:
            v, w = 0.0, 0.0
        else:
            v = v_r * math.cos(ed) + l2 * ex
            w = w_r + 2 * l3 * v_r * ey * math.cos(ed / 2) + l4 * math.sin(ed / 2)
        th = 0.2 if ti < 0 else 0.2 * math.exp(-1.5 * tp) * math.cos(3.0 * tp)
        if diverge_at is not None and ti > diverge_at:
            th = 0.2 + 2.0 * (ti - diverge_at)
        row = dict(x_m=x, y_m=y, delta_rad=d, v_mps=v, w_radps=w, theta_rad=th,
                   est_x_m=x + 0.02 * rng.standard_normal(), est_y_m=y + 0.02 * rng.standard_normal(),
                   est_delta_rad=d, est_v_mps=v, est_w_radps=w,
                   est_theta_rad=th + 0.003 * rng.standard_normal(),
                   ref_x_m=xr, ref_y_m=yr, ref_delta_rad=dr, ref_v_mps=v_r, ref_w_radps=w_r,
                   e_x_m=ex, e_y_m=ey, e_delta_rad=ed,
                   tau_v_nm=-2.0 * th, tau_w_nm=0.05 * (w - w_r),
                   v_d_mps=v, w_d_radps=w, mode=1.0 if ti < 0 else 2.0)
        for k, val in row.items():
            cols[k][i] = val
        if ti >= 0:
            x += v * math.cos(d) * dt
            y += v * math.sin(d) * dt
            d += w * dt
    cols["tau_l_nm"] = 0.5 * (cols["tau_v_nm"] - cols["tau_w_nm"])
    cols["tau_r_nm"] = 0.5 * (cols["tau_v_nm"] + cols["tau_w_nm"])
    return cols


# ---- the simulated world driven directly (tests/sim: world, sensors, faults) ------
# (hil_sim.world.World without the rig: a board from the default firmware, the
# inputs/outputs arrays, a tick driver that keeps what the sensors delivered)

def default_board(**over):
    """The default firmware's :class:`hil_sim.world.BoardConfig` (what
    hil_sim.rig.board_config reads from a configured firmware), fields replaced."""
    import dataclasses

    from hil_sim.rig import board_config
    return dataclasses.replace(board_config(Firmware().get_param), **over)


def make_world(profile="realistic", n=1, seeds=None, sensor=None, plant=None, faults=None,
               board=None, state0=None, **kw):
    """A :class:`hil_sim.world.World` of n vehicles on the default firmware's board:
    ``seeds`` default 1..n; ``sensor``/``plant`` overrides as hil_sim.world.resolve
    takes them; ``faults``: one list of spec strings (or Fault) for every vehicle,
    or a list of such lists (one per vehicle); ``state0``: one 9-state for all or
    (9, n); ``kw``: World's plant_rate_hz / plant_lag."""
    from hil_sim.faults import FaultSchedule
    from hil_sim.world import World, resolve

    seeds = list(range(1, n + 1)) if seeds is None else list(seeds)
    vals = resolve(profile, n, sensor=sensor, plant=plant)
    if faults is not None:
        per = faults if faults and isinstance(faults[0], (list, tuple)) else [faults] * n
        faults = [FaultSchedule.from_specs(f).faults for f in per]
    s0 = np.zeros((9, n))
    if state0 is not None:
        s = np.asarray(state0, dtype=float)
        s0[:] = s.reshape(9, 1) if s.size == 9 else s.reshape(9, n)
    return World(profile, seeds, vals, [board or default_board()] * n, s0, faults=faults, **kw)


def drive(world, ticks, release_tick=None, tau=None, before=None):
    """Run ``world`` for ticks 0..ticks-1 the way the rig's loop does (sense, then
    act; no firmware): released from ``release_tick`` on (run clock
    t = (k - release_tick) dt; None: held all along, t NaN); ``tau(k)`` -> the
    commanded torques (n, 2) of tick k (default 0); ``before(k)``: called
    before each tick's sensors (to set a state or an acceleration). Returns
    what the sensors delivered per tick: ``imu`` (ticks, n, 7) int16 register
    values, ``enc`` (ticks, n, 2), ``ranges`` (ticks, n, 4) float32 (held),
    ``new`` (ticks, n) UWB new masks, ``corrupt`` (ticks, n) corrupt masks,
    ``t`` the run clock, ``bursts`` the raw 14 bytes of every tick, and after
    each tick's act ``applied`` (ticks, n, 2) the motor torques and ``state``
    (ticks, n, 11) the plant states."""
    import math

    from hil_sim.world import cstruct_dtype

    n = world.n
    inputs = ffi.new("twip_inputs_t[]", n)
    outputs = ffi.new("twip_outputs_t[]", n)
    iv = np.frombuffer(ffi.buffer(inputs), dtype=cstruct_dtype("twip_inputs_t"))
    ov = np.frombuffer(ffi.buffer(outputs), dtype=cstruct_dtype("twip_outputs_t"))
    rows = []
    corrupt = np.zeros((ticks, n), dtype=np.uint8)
    applied = np.zeros((ticks, n, 2))
    states = np.zeros((ticks, n, world.view["state"].shape[1]))
    t_run = np.full(ticks, np.nan)
    for k in range(ticks):
        if before is not None:
            before(k)
        rel = release_tick is not None and k >= release_tick
        t = (k - release_tick) * world.dt_s if rel else math.nan
        t_run[k] = t
        world.sense(k, t, inputs)
        rows.append(iv.copy())
        corrupt[k] = world.view["corrupt_mask"]
        if tau is not None:
            cmd = np.broadcast_to(np.asarray(tau(k), dtype=float), (n, 2))
            ov["tau_left_nm"], ov["tau_right_nm"] = cmd[:, 0], cmd[:, 1]
        world.act(outputs, rel, t)
        applied[k] = world.view["applied_nm"]
        states[k] = world.view["state"]
    a = np.stack(rows)
    burst = a["imu_burst"]
    return {"imu": burst.copy().view(">i2").astype(np.int16), "bursts": burst,
            "enc": np.stack([a["enc_left"], a["enc_right"]], axis=-1).astype(np.int64),
            "ranges": a["uwb_range_m"], "new": a["uwb_new_mask"].astype(np.int64),
            "corrupt": corrupt.astype(np.int64), "t": t_run, "applied": applied,
            "state": states}


def max_rel_energy_drift(plant, seconds, dt):
    """The largest |E(t) - E(0)| / |E(0)| of ``plant`` stepped with zero torques
    for ``seconds`` in steps of ``dt`` (hil_sim.plant.Plant's energy)."""
    e0 = plant.energy()
    worst = 0.0
    for _ in range(int(round(seconds / dt))):
        plant.step(0.0, 0.0, dt)
        worst = max(worst, abs(plant.energy() - e0))
    return worst / abs(e0)


def link_settle(fw, data):
    """Feed link bytes and tick (upright, still) until they are parsed and the last
    signed frame is checked (LINK_RX_FRAMES frames, LINK_SIG_BLOCKS blocks per
    tick), then one tick more; returns the link counters from before the bytes."""
    s0 = fw.link_stats()
    assert fw.link_rx(data) == len(data)
    for _ in range(8 * len(data) + 2):
        hold_upright(fw, 1)
        st = fw.link_stats()
        if st["rx_parsed_bytes"] - s0["rx_parsed_bytes"] >= len(data) and not st["sig_rx_pending"]:
            break
    hold_upright(fw, 1)
    return s0
