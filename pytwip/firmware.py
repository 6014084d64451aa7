"""pytwip.Firmware: a thin wrapper over the C firmware object.

Every struct crossing the boundary is allocated once (``ffi.new`` in
``__init__``) and reused, so the control loop allocates nothing per tick.
C status codes become :class:`TwipError` with the firmware's own message.
"""
from __future__ import annotations

from typing import Dict, Iterable, Optional

from ._twip import ffi, lib
from .paths import path_to_struct

MODES = {"IDLE": lib.TWIP_MODE_IDLE, "BALANCE": lib.TWIP_MODE_BALANCE,
         "TRACK": lib.TWIP_MODE_TRACK, "MANUAL": lib.TWIP_MODE_MANUAL}
MODE_NAMES = {v: k for k, v in MODES.items()}
IMU_BURST_LEN = 14
TRAJECTORIES = {"circle": 0, "trifolium": 1, "hexagon": 2}
#: TRAJ_TYPE of a loaded user path (Firmware.load_path)
TRAJ_PATH = 3
INNER = {"P": 0, "S": 1, "2S": 2}
OUTER = {"D": 0, "B": 1}


REASONS = {getattr(lib, n): n[len("TWIP_REASON_"):] for n in dir(lib)
           if n.startswith("TWIP_REASON_")}
BOOT_ERRORS = {lib.TWIP_BOOT_ERR_NONE: "ok",
               lib.TWIP_BOOT_ERR_NO_DEVICE: "no device (I2C bus dead / NACK)",
               lib.TWIP_BOOT_ERR_WRONG_ID: "wrong device",
               lib.TWIP_BOOT_ERR_RESET_TIMEOUT: "DEVICE_RESET never cleared",
               lib.TWIP_BOOT_ERR_VERIFY: "register read-back mismatch",
               lib.TWIP_BOOT_ERR_CONFIG: "invalid start-up configuration"}
CAL_STATES = {lib.TWIP_CAL_IDLE: "idle", lib.TWIP_CAL_RUNNING: "running",
              lib.TWIP_CAL_DONE: "done", lib.TWIP_CAL_FAILED: "failed"}


class TwipError(RuntimeError):
    """A firmware call refused its input; ``status`` is the C status code."""

    def __init__(self, status: int, what: str):
        self.status = int(status)
        msg = ffi.string(lib.twip_status_str(self.status)).decode()
        super().__init__(f"{what}: {msg} (status {self.status})")


def check(status: int, what: str) -> int:
    if status != lib.TWIP_OK:
        raise TwipError(status, what)
    return status


def struct_to_dict(cdata) -> Dict[str, object]:
    """Copy a cffi struct (pointer or value) into a plain dict (arrays → lists)."""
    t = ffi.typeof(cdata)
    if t.kind == "pointer":
        t = t.item
        cdata = cdata[0]
    out = {}
    for name, field in t.fields:
        v = getattr(cdata, name)
        if field.type.kind == "array":
            v = list(v)
        elif field.type.kind == "struct":
            v = struct_to_dict(ffi.addressof(cdata, name))
        out[name] = v
    return out


class _Bus:
    """What the board's user pointer carries during Firmware.boot_imu."""

    def __init__(self, device):
        self.device = device
        self.exc = None


@ffi.def_extern(error=False)
def twip_py_i2c_write(user, dev_addr, reg, data, n):
    bus = ffi.from_handle(user)
    if bus.exc is not None or dev_addr != lib.TWIP_MPU_I2C_ADDR:
        return False
    try:
        return bool(bus.device.i2c_write(int(reg), bytes(ffi.buffer(data, n))))
    except Exception as e:  # a bug in the device model: re-raised after the boot
        bus.exc = e
        return False


@ffi.def_extern(error=False)
def twip_py_i2c_read(user, dev_addr, reg, data, n):
    bus = ffi.from_handle(user)
    if bus.exc is not None or dev_addr != lib.TWIP_MPU_I2C_ADDR:
        return False
    try:
        got = bus.device.i2c_read(int(reg), int(n))
    except Exception as e:
        bus.exc = e
        return False
    if got is None or len(got) != n:
        return False
    ffi.memmove(data, bytes(got), n)
    return True


def boot_imu(fw, device) -> None:
    """:meth:`Firmware.boot_imu` on a bare ``twip_fw_t *`` (e.g. one vehicle of a
    ``twip_fw_t[N]`` batch array that no Firmware object owns)."""
    bus = _Bus(device)
    handle = ffi.new_handle(bus)
    board = ffi.new("twip_board_t *")
    board.i2c_write = lib.twip_py_i2c_write
    board.i2c_read = lib.twip_py_i2c_read
    board.user = handle
    st = lib.twip_imu_boot(fw, board)
    if bus.exc is not None:
        raise bus.exc
    if st != lib.TWIP_OK:
        b = fw.boot
        why = BOOT_ERRORS.get(b.error, f"error {b.error}")
        if b.error == lib.TWIP_BOOT_ERR_WRONG_ID:
            why += f" (WHO_AM_I 0x{b.who_am_i:02X}, expected 0x68)"
        elif b.state == lib.TWIP_BOOT_FAILED and b.error != lib.TWIP_BOOT_ERR_NONE:
            why += f" (register 0x{b.failed_reg:02X}, {b.attempts} attempt(s))"
        elif st == lib.TWIP_ERR_STATE:
            why = "refused while armed"
        raise TwipError(st, f"boot_imu: {why}")


def parse_ctrl(ctrl: str):
    """'2S-B' → (inner, outer) codes; clear error otherwise."""
    try:
        inner, outer = ctrl.upper().split("-")
        return INNER[inner], OUTER[outer]
    except (ValueError, KeyError):
        raise ValueError(f"unknown controller {ctrl!r}: expected INNER-OUTER with INNER in "
                         f"{sorted(INNER)} and OUTER in {sorted(OUTER)}, e.g. 2S-B") from None


def run_duration_s(fw) -> float:
    """:meth:`Firmware.run_duration_s` on a bare ``twip_fw_t *`` (e.g. one
    vehicle of a ``twip_fw_t[N]`` batch array that no Firmware object owns)."""
    r = ffi.new("twip_traj_run_t *")
    check(lib.twip_get_run_time(fw, r), "run time")
    return int(r.n_units) * float(r.unit_s) + float(r.hold_s)


def default_duration_s(traj, params: Optional[Dict[str, float]] = None) -> float:
    """The default run length after release of ``traj`` (a built-in name or a
    fitted path, pytwip.paths.PathSpec) with the firmware parameters ``params``
    (e.g. ``{"TRAJ_HEX_V": 1.0}``): what the firmware says
    (:meth:`Firmware.run_duration_s`) on a scratch instance so configured."""
    if isinstance(traj, str):
        if traj not in TRAJECTORIES:
            raise ValueError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")
        fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj]})
    else:
        fw = Firmware({"TRAJ_TYPE": TRAJ_PATH}, path=traj)
    for name, value in (params or {}).items():
        fw.set_param(name, value)
    return fw.run_duration_s()


class Firmware:
    """One firmware instance (one vehicle)."""

    def __init__(self, params: Optional[Dict[str, float]] = None, path=None):
        self._cfg = ffi.new("twip_cfg_t *")
        lib.twip_cfg_defaults(self._cfg)
        self._fw = ffi.new("twip_fw_t *")
        check(lib.twip_init(self._fw, self._cfg), "twip_init")
        self.inputs = ffi.new("twip_inputs_t *")
        self.outputs = ffi.new("twip_outputs_t *")
        self._state = ffi.new("twip_state_t *")
        self._ref = ffi.new("twip_ref_t *")
        self._ctrl = ffi.new("twip_control_out_t *")
        self._f = ffi.new("float[3]")
        self._link_stats = ffi.new("twip_link_stats_t *")
        self._link_buf = ffi.new("uint8_t[]", 4096)
        self._imu_buf = ffi.cast("uint8_t *", ffi.addressof(self.inputs[0], "imu_burst"))
        self._path = ffi.new("twip_path_t *")
        self._bad_seg = ffi.new("uint32_t *")
        if path is not None:
            self.load_path(path)   # before the parameters: TRAJ_TYPE = 3 needs it
        for name, value in (params or {}).items():
            self.set_param(name, value)

    # -- the control tick -------------------------------------------------
    def step(self):
        """Run one tick on ``self.inputs``; returns ``self.outputs`` (reused)."""
        lib.twip_step(self._fw, self.inputs, self.outputs)
        return self.outputs

    def set_imu_burst(self, burst: bytes) -> None:
        if len(burst) != IMU_BURST_LEN:
            raise ValueError(f"an MPU-6050 burst is {IMU_BURST_LEN} bytes, got {len(burst)}")
        ffi.memmove(self._imu_buf, burst, 14)

    # -- start-up -----------------------------------------------------------
    def boot_imu(self, device) -> None:
        """Run the firmware's MPU-6050 start-up (reset, wake, WHO_AM_I,
        configure, verify) through ``device.i2c_write(reg, data) -> bool`` and
        ``device.i2c_read(reg, n) -> bytes | None``. Raises :class:`TwipError`
        with the reason on a dead bus, a wrong WHO_AM_I or a verify failure
        (arming then stays refused with IMU_BOOT_FAILED). On success the gyro
        calibration runs over the next CAL_TIME_S of still IDLE ticks."""
        boot_imu(self._fw, device)

    def boot_info(self) -> Dict[str, object]:
        """The last start-up result (twip_mpu_boot_info_t fields) plus the
        calibration: cal_state ('idle'/'running'/'done'/'failed'),
        cal_bias_radps, cal_restarts, cal_count."""
        b = struct_to_dict(ffi.addressof(self._fw[0], "boot"))
        c = self._fw.cal
        b["cal_state"] = CAL_STATES.get(c.state, "?")
        b["cal_bias_radps"] = list(c.bias_radps)
        b["cal_restarts"] = int(c.restarts)
        b["cal_count"] = int(c.count)
        return b

    def arm_reason(self) -> str:
        """Why arming would be refused now ('NONE': it would be accepted)."""
        return REASONS.get(lib.twip_arm_check(self._fw), "?")

    # -- commands ---------------------------------------------------------
    def arm(self) -> None:
        check(lib.twip_arm(self._fw, True), "arm")

    def disarm(self) -> None:
        check(lib.twip_arm(self._fw, False), "disarm")

    def set_mode(self, mode) -> None:
        code = MODES[mode.upper()] if isinstance(mode, str) else int(mode)
        check(lib.twip_set_mode(self._fw, code), f"set mode {mode}")

    @property
    def mode(self) -> str:
        return MODE_NAMES.get(lib.twip_get_mode(self._fw), "?")

    @property
    def armed(self) -> bool:
        return bool(lib.twip_get_armed(self._fw))

    # -- parameters -------------------------------------------------------
    def _index(self, name: str) -> int:
        i = lib.twip_param_index_fw(self._fw, name.upper().encode())
        if i < 0:
            raise KeyError(f"unknown parameter {name!r}")
        return i

    def set_param(self, name: str, value: float) -> None:
        check(lib.twip_param_write(self._fw, self._index(name), float(value)),
              f"set parameter {name}={value}")

    def get_param(self, name: str) -> float:
        v = ffi.new("float *")
        check(lib.twip_param_read(self._fw, self._index(name), v), f"read parameter {name}")
        return v[0]

    @staticmethod
    def param_table() -> list:
        """Every parameter: name, type, default, min, max, unit, description, and
        armed_ok (may be written while armed)."""
        rows = []
        v = ffi.new("float *")
        for i in range(lib.twip_param_count()):
            d = lib.twip_param_desc(i)
            lib.twip_param_default(i, v)
            rows.append({"name": ffi.string(d.name).decode(), "type": int(d.type),
                         "default": v[0], "min": d.min, "max": d.max,
                         "unit": ffi.string(d.unit).decode(), "desc": ffi.string(d.desc).decode(),
                         "armed_ok": bool(d.groups & lib.TWIP_PARAM_ARMED_OK)})
        return rows

    def params(self) -> Dict[str, float]:
        v = ffi.new("float *")
        out = {}
        for i in range(lib.twip_param_count()):
            lib.twip_param_read(self._fw, i, v)
            out[ffi.string(lib.twip_param_desc(i).name).decode()] = v[0]
        return out

    # -- users' paths (TRAJ_TYPE = 3) -------------------------------------------
    def load_path(self, spec) -> None:
        """Load a fitted path (pytwip.paths.PathSpec, or anything with n_seg,
        seg_s, closed, coeffs[k, 0|1, i]) into the firmware (twip_path_load,
        disarmed only). Select it with TRAJ_TYPE = 3. A refused path raises
        TwipError naming the failing segment and changes nothing."""
        p = path_to_struct(spec, ffi, self._path)
        st = lib.twip_path_load(self._fw, p)
        if st != lib.TWIP_OK:
            what = "load path"
            if st != lib.TWIP_ERR_STATE:
                lib.twip_path_validate(p, self._bad_seg)
                k = int(self._bad_seg[0])
                what += f" {getattr(spec, 'source', '')}".rstrip()
                what += f" (segment {k})" if k < int(p.n_seg) else ""
            else:
                what += " (refused while armed)"
            raise TwipError(st, what)

    @property
    def path_loaded(self) -> bool:
        return bool(self._fw.path_loaded)

    # -- the MAVLink command link (docs/link.md) -----------------------------
    def link_rx(self, data: bytes) -> int:
        """Queue received bytes as a UART RX ISR would (parsed inside step(),
        at most LINK_RX_BUDGET per tick). Returns how many were accepted; the
        rest are counted as RX overflow drops."""
        data = bytes(data)
        if not data:
            return 0
        return int(lib.twip_link_rx(self._fw, data, len(data)))

    def link_tx(self, max_bytes: int = 4096) -> bytes:
        """Drain up to max_bytes of the frames the firmware queued for sending."""
        max_bytes = int(max_bytes)
        if max_bytes <= 0:
            return b""
        if max_bytes > len(self._link_buf):
            self._link_buf = ffi.new("uint8_t[]", max_bytes)
        n = lib.twip_link_tx(self._fw, self._link_buf, max_bytes)
        return bytes(ffi.buffer(self._link_buf, n))

    # -- signing key, wired/USB provisioning path (docs/security.md) ------------
    def set_signing_key(self, key: bytes, timestamp_10us: int = 0) -> None:
        """Install a 32-byte MAVLink 2 signing key over the trusted wired path
        (disarmed only). From then on the link requires signed frames."""
        key = bytes(key)
        check(lib.twip_link_set_key(self._fw, key, len(key), int(timestamp_10us)), "set signing key")

    def clear_signing_key(self) -> None:
        """Wired path: back to the factory, unsigned state (disarmed only)."""
        check(lib.twip_link_clear_key(self._fw), "clear signing key")

    def signing_key_id(self) -> int:
        """Fingerprint of the installed key (first 48 bits of SHA-256(key)), 0 if none."""
        out = ffi.new("uint64_t *")
        check(lib.twip_link_key_id(self._fw, out), "signing key id")
        return int(out[0])

    def signing_timestamp(self) -> int:
        """The firmware's signing timestamp (10 us units since 2015-01-01)."""
        return int(lib.twip_link_sign_timestamp(self._fw))

    def link_stats(self) -> Dict[str, object]:
        """The link's counters (bytes/frames each way, drops by reason, commands,
        parameters, failsafe stage, GCS heartbeat age)."""
        check(lib.twip_link_get_stats(self._fw, self._link_stats), "link stats")
        return struct_to_dict(self._link_stats)

    # -- observation ------------------------------------------------------
    def state(self) -> Dict[str, float]:
        lib.twip_get_state(self._fw, self._state)
        return struct_to_dict(self._state)

    def ref(self) -> Dict[str, float]:
        lib.twip_get_ref(self._fw, self._ref)
        return struct_to_dict(self._ref)

    def control(self) -> Dict[str, object]:
        lib.twip_get_control(self._fw, self._ctrl)
        return struct_to_dict(self._ctrl)

    def _est_cov(self):
        n = int(lib.TWIP_EST_NUM_STATES)
        c = ffi.new(f"float[{n}][{n}]")
        check(lib.twip_estimator_get_cov(ffi.addressof(self._fw.est), c), "estimator covariance")
        return [[float(c[i][j]) for j in range(n)] for i in range(n)]

    def estimator_diag(self) -> Dict[str, object]:
        """The EKF's diagnostics (firmware/include/twip/estimator.h), cheap enough
        to read every tick: position valid / re-acquisition pending, the
        covariance P of (x, y, delta, k_v, k_w) as a 5x5 list (as of this tick), the
        scale estimates kv and kw, totals of accepted and
        gated ranges, LS-fix snaps and re-acquisitions, this tick's accepted /
        gated anchors as bit masks, the start-up confirmation / fix check
        (pos_init, n_confirm, n_init_restarts, n_lost_by_fix, last_fix_dist_m), and per anchor
        (``anchors``, a list of 4 dicts): n_accepted, n_gated,
        n_consecutive_gated, last_range_m, last_innovation_m, last_nis,
        last_result (0 none, 1 accepted, 2 gated)."""
        e = self._fw.est
        return {
            "pos_valid": bool(e.pos_valid),
            "reacquire_pending": bool(e.reacquire_pending),
            "P": self._est_cov(),                    # (x, y, delta, k_v, k_w) as of this tick
            "kv": float(e.kv),                       # speed-scale estimate: moves at (1 + kv) v
            "kw": float(e.kw),                       # yaw-rate-scale estimate: turns at (1 + kw) w
            "n_range_accepted": int(e.n_range_accepted),
            "n_range_gated": int(e.n_range_gated),
            "n_consecutive_gated": int(e.n_consecutive_gated),
            "n_fix_snaps": int(e.n_fix_snaps),
            "n_reacquired": int(e.n_reacquired),
            "pos_init": bool(e.pos_init),            # the estimate runs (first UWB fix snapped)
            "n_confirm": int(e.n_confirm),           # fixes agreeing since the last snap
            "n_init_restarts": int(e.n_init_restarts),  # unconfirmed estimates re-snapped
            "n_lost_by_fix": int(e.n_lost_by_fix),   # fix check: lost, re-acquired
            "last_fix_dist_m": float(e.last_fix_dist_m),
            "accepted_mask": int(e.accepted_mask),   # this tick's accepted ranges (bit i: anchor i)
            "gated_mask": int(e.gated_mask),         # this tick's gated ranges
            "anchors": [struct_to_dict(ffi.addressof(e.anchor, i)) for i in range(lib.TWIP_EST_NUM_ANCHORS)],
        }

    def run_duration_s(self) -> float:
        """The default length of a run after release for the configured
        trajectory (``twip_get_run_time``, docs/model.md §3.6: circle 30 s,
        trifolium one period, hexagon two laps, a path one lap when closed or
        itself plus 5 s of final hold when open). The firmware's parts
        ``n_units x unit_s + hold_s`` are combined here in double, so a path of
        n_seg segments lasts exactly n_seg x seg_s (not its float32 rounding)."""
        return run_duration_s(self._fw)

    def start_pose(self):
        f = self._f
        check(lib.twip_get_start_pose(self._fw, f, f + 1, f + 2), "start pose")
        return f[0], f[1], f[2]

    @property
    def raw(self):
        """The underlying ``twip_fw_t *`` (for tests and fast loops)."""
        return self._fw
