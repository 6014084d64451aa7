"""The MPU-6050's register map: the I2C device the firmware boots on.

This is the part as the firmware's start-up sees it over the board's I2C
functions (``Firmware.boot_imu(device)``, ``hil_sim.rig.boot_imu``): reset,
wake, WHO_AM_I, configuration, read-back. The rig reads the configuration the
firmware wrote (CONFIG, SMPLRT_DIV, GYRO_CONFIG, ACCEL_CONFIG) back from it and
builds the world's IMU to it. The signal — DLPF, per-unit errors, noise,
quantisation, the imu-stuck fault — is not here: it is the world's MPU-6050
signal model (``hil_sim.world``, hil_sim/csrc/twip_world.c; docs/model.md §5),
which writes the 14-byte burst straight into the firmware's inputs each tick.
Numbers are from the InvenSense datasheet PS-MPU-6000A rev 3.4 and the register
map RM-MPU-6000A rev 4.2::

    dev = Mpu6050Device()                           # power-on state
    dev.i2c_write(0x6B, b"\\x01")                    # wake, PLL on gyro X
    dev.i2c_write(0x19, bytes([0, 3, 0x08, 0x08]))  # 1 kHz, DLPF 3, +-500 dps, +-4 g
    dev.set_burst(raw14)                            # a sample, if a test needs one
    raw = dev.i2c_read(0x3B, 14)                    # the burst registers

Register behaviour (RM p.8 reset values, §1.2):

* Power-on / DEVICE_RESET: every register 0x00 except PWR_MGMT_1 = 0x40 (SLEEP)
  and WHO_AM_I = 0x68 (``who_am_i=`` makes a wrong part for fault tests).
* Reads and writes auto-increment the register address (wrapping 0x7F -> 0x00).
  Writes to read-only registers (INT_STATUS, the data registers, FIFO_COUNT,
  WHO_AM_I, ...) and to unmapped addresses are acknowledged and ignored.
  Register addresses 0x80..0xFF are not acknowledged (``False`` / ``None``).
* PWR_MGMT_1 0x6B: DEVICE_RESET (bit 7) restores the reset values at once; the
  bit reads back 0 (self-clearing; the real part needs ~100 ms, not modelled; the
  rest of that write is dropped). SLEEP (bit 6) and CLKSEL (bits 2:0) decide
  whether the sample clock runs (:attr:`running`: awake and CLKSEL 0..3;
  4/5 select an external clock this board has not got, 6 is reserved and 7
  stops the clock). TEMP_DIS, CYCLE and PWR_MGMT_2 are stored, not modelled.
* CONFIG 0x1A DLPF_CFG (bits 2:0) and SMPLRT_DIV 0x19 set the sample rate,
  gyro output rate / (1 + SMPLRT_DIV), the gyro output rate being 8 kHz with
  DLPF_CFG = 0 or 7 and 1 kHz otherwise (RM p.12; :data:`DLPF_TABLE`, which the
  world's signal model also reads for the DLPF's bandwidth and delay).
* GYRO_CONFIG 0x1B / ACCEL_CONFIG 0x1C: FS_SEL / AFS_SEL in bits 4:3
  (:attr:`gyro_fs_sel`, :attr:`accel_fs_sel`); the self-test bits are stored.
* Data 0x3B..0x48 (ACCEL_X/Y/Z, TEMP, GYRO_X/Y/Z, big-endian int16): nothing
  samples a signal here, so they read 0 unless :meth:`set_burst` puts a sample
  there (tests). A sample lands only while the sample clock runs, and then sets
  INT_STATUS 0x3A bit 0 (DATA_RDY) when INT_ENABLE 0x38 bit 0 is set; reading
  INT_STATUS clears it (any read clears it when INT_PIN_CFG 0x37 bit 4
  INT_RD_CLEAR is set).
* SIGNAL_PATH_RESET 0x68 self-clears; USER_CTRL 0x6A bit 0 (SIG_COND_RESET)
  clears the data registers and self-clears. FIFO, I2C master and the DMP are
  not modelled (FIFO_COUNT reads 0, writes to FIFO_R_W are dropped).

Fault: ``set_fault(bus_dead=True)`` -> every read returns None and every write
False (the part does not acknowledge).
"""
from __future__ import annotations

# ----------------------------------------------------------------- register map
REG_SELF_TEST_X = 0x0D
REG_SMPLRT_DIV = 0x19
REG_CONFIG = 0x1A
REG_GYRO_CONFIG = 0x1B
REG_ACCEL_CONFIG = 0x1C
REG_FIFO_EN = 0x23
REG_INT_PIN_CFG = 0x37
REG_INT_ENABLE = 0x38
REG_INT_STATUS = 0x3A
REG_ACCEL_XOUT_H = 0x3B
REG_TEMP_OUT_H = 0x41
REG_GYRO_XOUT_H = 0x43
REG_GYRO_ZOUT_L = 0x48
REG_SIGNAL_PATH_RESET = 0x68
REG_USER_CTRL = 0x6A
REG_PWR_MGMT_1 = 0x6B
REG_PWR_MGMT_2 = 0x6C
REG_FIFO_COUNTH = 0x72
REG_FIFO_R_W = 0x74
REG_WHO_AM_I = 0x75

BURST_LEN = 14
WHO_AM_I_DEFAULT = 0x68
PWR_MGMT_1_RESET = 0x40

PWR1_DEVICE_RESET = 0x80
PWR1_SLEEP = 0x40
PWR1_TEMP_DIS = 0x08
PWR1_CLKSEL_MASK = 0x07
INT_DATA_RDY = 0x01
INT_PIN_CFG_RD_CLEAR = 0x10
USER_CTRL_SIG_COND_RESET = 0x01

#: registers a write reaches (RM p.8: R/W or W); all others ignore writes
WRITABLE_REGISTERS = frozenset(
    list(range(0x0D, 0x11)) + list(range(0x19, 0x1D)) + [REG_FIFO_EN]
    + list(range(0x24, 0x36)) + [REG_INT_PIN_CFG, REG_INT_ENABLE]
    + list(range(0x63, 0x68)) + [REG_SIGNAL_PATH_RESET, 0x69, REG_USER_CTRL,
                                 REG_PWR_MGMT_1, REG_PWR_MGMT_2])
# FIFO_R_W (0x74) feeds the FIFO, which is not modelled: writes are dropped.

#: DLPF_CFG -> (accel BW Hz, accel delay s, gyro BW Hz, gyro delay s, gyro output rate Hz)
#: (register map RM-MPU-6000A, CONFIG table); 7 is reserved and behaves as 0.
#: The one copy: hil_sim.world's signal model takes the bandwidths and delays from it.
DLPF_TABLE = {
    0: (260.0, 0.0e-3, 256.0, 0.98e-3, 8000.0),
    1: (184.0, 2.0e-3, 188.0, 1.9e-3, 1000.0),
    2: (94.0, 3.0e-3, 98.0, 2.8e-3, 1000.0),
    3: (44.0, 4.9e-3, 42.0, 4.8e-3, 1000.0),
    4: (21.0, 8.5e-3, 20.0, 8.3e-3, 1000.0),
    5: (10.0, 13.8e-3, 10.0, 13.4e-3, 1000.0),
    6: (5.0, 19.0e-3, 5.0, 18.6e-3, 1000.0),
}
DLPF_TABLE[7] = DLPF_TABLE[0]


def _as_bytes(data) -> bytes:
    """``data`` as bytes (a bytes-like object or a sequence of 0..255); ValueError otherwise."""
    try:
        if isinstance(data, (int, str)):
            raise TypeError
        return bytes(data)
    except (TypeError, ValueError):
        raise ValueError(f"data must be bytes (values 0..255), got {data!r}") from None


class Mpu6050Device:
    """One MPU-6050's register file on the board's I2C bus (see the module
    docstring). ``registers``: the 128 registers as they are."""

    def __init__(self, *, who_am_i: int = WHO_AM_I_DEFAULT) -> None:
        if isinstance(who_am_i, bool) or not isinstance(who_am_i, int) or not 0 <= who_am_i <= 255:
            raise ValueError(f"who_am_i must be an int 0..255, got {who_am_i!r}")
        self.who_am_i = who_am_i
        self.registers = bytearray(128)
        self.bus_dead = False
        self._power_on()

    def _power_on(self) -> None:
        r = self.registers
        r[:] = bytes(128)
        r[REG_PWR_MGMT_1] = PWR_MGMT_1_RESET
        r[REG_WHO_AM_I] = self.who_am_i

    def reset(self) -> None:
        """Power cycle: the reset values."""
        self._power_on()

    def set_fault(self, bus_dead: bool = False) -> None:
        """Fault hook: a dead bus (no ACK)."""
        if not isinstance(bus_dead, bool):
            raise ValueError("set_fault flags must be bools")
        self.bus_dead = bus_dead

    # ------------------------------------------------------------- views
    @property
    def dlpf_cfg(self) -> int:
        return self.registers[REG_CONFIG] & 0x07

    @property
    def gyro_output_rate_hz(self) -> float:
        return DLPF_TABLE[self.dlpf_cfg][4]

    @property
    def sample_rate_hz(self) -> float:
        """Gyro output rate / (1 + SMPLRT_DIV): the data-register update rate."""
        return self.gyro_output_rate_hz / (1 + self.registers[REG_SMPLRT_DIV])

    @property
    def gyro_fs_sel(self) -> int:
        return (self.registers[REG_GYRO_CONFIG] >> 3) & 3

    @property
    def accel_fs_sel(self) -> int:
        return (self.registers[REG_ACCEL_CONFIG] >> 3) & 3

    @property
    def running(self) -> bool:
        """Awake with a running sample clock (CLKSEL 0..3)."""
        p = self.registers[REG_PWR_MGMT_1]
        return not (p & PWR1_SLEEP) and (p & PWR1_CLKSEL_MASK) <= 3

    def burst(self) -> bytes:
        """The 14 data bytes 0x3B..0x48 as they are (no bus, no side effects)."""
        return bytes(self.registers[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN])

    def set_burst(self, data) -> bool:
        """A sample into the data registers 0x3B..0x48 (14 bytes, e.g.
        ``hil_sim.sensors.encode_mpu6050``), as the part's sampling would write
        it: only while the sample clock runs (True; False when asleep or
        stopped: the registers keep their contents), setting DATA_RDY when
        INT_ENABLE's DATA_RDY_EN is set."""
        raw = _as_bytes(data)
        if len(raw) != BURST_LEN:
            raise ValueError(f"a burst must be {BURST_LEN} bytes, got {len(raw)}")
        if not self.running:
            return False
        r = self.registers
        r[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN] = raw
        if r[REG_INT_ENABLE] & INT_DATA_RDY:
            r[REG_INT_STATUS] |= INT_DATA_RDY
        return True

    # ------------------------------------------------------------- I2C
    def i2c_write(self, reg: int, data) -> bool:
        """Write bytes from ``reg`` on, auto-incrementing. False = NACK (bus dead
        or a register address above 0x7F)."""
        if self.bus_dead:
            return False
        if isinstance(reg, bool) or not isinstance(reg, int) or not 0 <= reg <= 0xFF:
            raise ValueError(f"register address must be an int 0..255, got {reg!r}")
        if reg > 0x7F:
            return False
        vals = _as_bytes(data)
        r = self.registers
        for k, b in enumerate(vals):
            a = (reg + k) & 0x7F
            if a not in WRITABLE_REGISTERS:
                continue
            if a == REG_PWR_MGMT_1 and b & PWR1_DEVICE_RESET:
                self._power_on()
                return True
            if a == REG_SIGNAL_PATH_RESET:
                r[a] = 0                          # self-clearing
            elif a == REG_USER_CTRL:
                r[a] = b & ~USER_CTRL_SIG_COND_RESET & 0xFF
                if b & USER_CTRL_SIG_COND_RESET:
                    r[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN] = bytes(BURST_LEN)
            else:
                r[a] = b
        return True

    def i2c_read(self, reg: int, n: int) -> bytes | None:
        """Read ``n`` bytes from ``reg`` on, auto-incrementing (wrapping at 0x7F).
        None = bus dead or a register address above 0x7F."""
        if self.bus_dead:
            return None
        if isinstance(reg, bool) or not isinstance(reg, int) or not 0 <= reg <= 0xFF:
            raise ValueError(f"register address must be an int 0..255, got {reg!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 256:
            raise ValueError(f"read length must be an int 0..256, got {n!r}")
        if reg > 0x7F:
            return None
        r = self.registers
        if reg + n <= 0x80:
            out = bytes(r[reg:reg + n])
        else:
            out = bytes(r[(reg + k) & 0x7F] for k in range(n))
        covers = (reg <= REG_INT_STATUS < reg + n
                  or (reg + n > 0x80 and REG_INT_STATUS < reg + n - 0x80))
        if n and (covers or r[REG_INT_PIN_CFG] & INT_PIN_CFG_RD_CLEAR):
            r[REG_INT_STATUS] &= ~INT_DATA_RDY & 0xFF
        return out


def wake_and_configure(dev, *, smplrt_div: int = 0, dlpf_cfg: int = 3, gyro_fs_sel: int = 1,
                       accel_fs_sel: int = 1, clksel: int = 1) -> bool:
    """The start-up writes a firmware would do (for tools and tests that run
    without the firmware's own boot): wake with CLKSEL, then SMPLRT_DIV, CONFIG,
    GYRO_CONFIG, ACCEL_CONFIG in one auto-incrementing write. False on a NACK."""
    for name, v, hi in (("smplrt_div", smplrt_div, 255), ("dlpf_cfg", dlpf_cfg, 7),
                        ("gyro_fs_sel", gyro_fs_sel, 3), ("accel_fs_sel", accel_fs_sel, 3),
                        ("clksel", clksel, 7)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
            raise ValueError(f"{name} must be an int 0..{hi}, got {v!r}")
    return (dev.i2c_write(REG_PWR_MGMT_1, bytes([clksel]))
            and dev.i2c_write(REG_SMPLRT_DIV, bytes([smplrt_div, dlpf_cfg, gyro_fs_sel << 3,
                                                      accel_fs_sel << 3])))
