"""Fake devices: what the tests and the digital twin put under the real drivers.

:class:`FakeMPU6050Bus` is a register-level MPU-6050 on an smbus2-style bus: it keeps the
register file, honours reset, sleep, the range and rate registers, and answers the 14-byte
burst from 0x3B with the specific force and rate a sensor at radius r on link 1 measures
for the true state a ``source(t) -> (theta, theta_d, theta_dd)`` gives (the twin's plant),
plus gyro noise, bias and bias random walk, accelerometer noise and bias, quantisation and
saturation, and optional I2C errors (``OSError(121)``, EREMOTEIO, at a given rate).

:class:`FakePigpio` stands for a ``pigpio.pi()`` connection, :func:`make_fake_pwm_tree`
builds a sysfs PWM tree in a folder, :func:`mock_pin_factory` is gpiozero's own
``MockFactory`` with PWM pins.  :func:`fake_servo_backend` builds any of the three with a
probe that reads the pulse back *from the fake hardware* (pigpio's table, the sysfs files,
the mock pin's duty cycle), which is what the twin's servo follows.

The sensor model of a sample (:func:`imu_sample_words`) is one function written once in the
plain Python numba compiles (:mod:`acrolearn._jit`): compiled where numba is installed, plain
Python on the Pi, with the same IEEE operations in the same order either way, so the words
it gives are the same bit for bit.  The fake is the device, not the runtime: the drivers it
answers stay plain Python.
"""

from __future__ import annotations

import errno
import math
from pathlib import Path

import numpy as np

from acrolearn._jit import njit
from acrolearn.rig.hal.mpu6050 import (
    ACCEL_AFS_SEL,
    ACCEL_CONFIG,
    ACCEL_LSB_PER_G,
    ACCEL_XOUT_H,
    BURST_LENGTH,
    CONFIG,
    DEVICE_RESET,
    G0,
    GYRO_CONFIG,
    GYRO_FS_SEL,
    GYRO_LSB_PER_DPS,
    PWR_MGMT_1,
    SLEEP,
    SMPLRT_DIV,
    TEMP_LSB_PER_C,
    TEMP_OFFSET_C,
    WHO_AM_I,
)
from acrolearn.rig.hal.servo import GpiozeroPwm, PigpioPwm, SysfsPwm


def _eremoteio():
    return OSError(errno.EREMOTEIO, "Remote I/O error")


def _word(v: float) -> int:
    """Round and saturate to a signed 16-bit word."""
    return int(min(max(round(v), -32768), 32767))


@njit
def specific_force_rate(theta, theta_d, theta_dd, r, g):
    """(radial, tangential) specific force [m/s^2] and rate [rad/s] at radius ``r`` on link 1."""
    f_rad = -r * theta_d * theta_d - g * math.cos(theta)
    f_tan = r * theta_dd + g * math.sin(theta)
    return f_rad, f_tan, theta_d


@njit
def _sat16(v):
    """``_word``: round half to even, then saturate to a signed 16-bit word."""
    w = round(v)
    if w < -32768:
        return -32768
    if w > 32767:
        return 32767
    return w


@njit
def imu_sample_words(theta, theta_d, theta_dd, r, g, axes, signs, bias_accel, bias_gyro, draws, walk_step,
                     accel_noise, gyro_noise, ka, kg, temp_word, out):
    """One burst's seven words (ax, ay, az, temp, gx, gy, gz) into ``out`` (int64[7]).

    ``axes``/``signs``: index and sign of the radial, tangential and gyro axes; ``draws``:
    standard normals, three for the gyro bias walk first when ``walk_step`` > 0 (which
    updates ``bias_gyro`` in place), then three accelerometer and three gyro noise draws.
    The arithmetic is that of the numpy form ``acc + bias + noise * draws`` element by element.
    """
    k = 0
    if walk_step > 0.0:
        for i in range(3):
            bias_gyro[i] = bias_gyro[i] + walk_step * draws[i]
        k = 3
    f_rad, f_tan, rate = specific_force_rate(theta, theta_d, theta_dd, r, g)
    for i in range(3):
        a = 0.0
        if i == axes[1]:
            a = signs[1] * f_tan
        elif i == axes[0]:
            a = signs[0] * f_rad
        out[i] = _sat16(((a + bias_accel[i]) + accel_noise * draws[k + i]) * ka)
        w = signs[2] * rate if i == axes[2] else 0.0
        out[4 + i] = _sat16(((w + bias_gyro[i]) + gyro_noise * draws[k + 3 + i]) * kg)
    out[3] = temp_word


class FakeMPU6050Bus:
    """A register-level MPU-6050 at ``address`` on a fake I2C bus.

    ``imu`` is the :class:`acrolearn.config.rig.ImuSettings` (radius and axis mapping of
    the mounting), ``twin`` the :class:`acrolearn.config.rig.TwinSettings` (noise, bias,
    errors).  ``clock()`` gives the time of a read; with ``advance`` (the simulated clock's)
    every transaction takes ``twin.i2c_read_seconds``.
    """

    def __init__(self, source, imu, twin, clock, g: float = 9.81, advance=None, who_am_i: int = 0x68,
                 rng: np.random.Generator | None = None):
        self.source = source
        self.imu = imu
        self.tw = twin
        self.clock = clock
        self.advance = advance
        self.g = g
        self.address = imu.address
        self.rng = rng if rng is not None else np.random.default_rng(twin.seed)
        self.regs = bytearray(128)
        self._who = who_am_i
        self._power_on_reset()
        self.writes: list[tuple[int, int]] = []  # every register write, in order
        self.transactions = 0
        self.burst_reads = 0
        self.errors_injected = 0
        self.online = True  # False: the device stops answering (unplugged)
        self.bias_gyro = np.array([0.0, 0.0, 0.0])
        self.bias_gyro[self._axis_index(imu.gyro_axis)] = math.radians(twin.gyro_bias_dps) * self._sign(imu.gyro_axis)
        others = [i for i in range(3) if i != self._axis_index(imu.gyro_axis)]
        self.bias_gyro[others[0]] = math.radians(-0.7)
        self.bias_gyro[others[1]] = math.radians(0.4)
        self.bias_accel = np.full(3, float(twin.accel_bias))
        self._t_last = None
        names = (imu.radial_axis, imu.tangential_axis, imu.gyro_axis)
        self._axes = np.array([self._axis_index(n) for n in names], dtype=np.int64)
        self._signs = np.array([self._sign(n) for n in names])
        self._words = np.zeros(7, dtype=np.int64)

    # -- helpers ---------------------------------------------------------------------
    @staticmethod
    def _axis_index(name: str) -> int:
        return "xyz".index(name[1])

    @staticmethod
    def _sign(name: str) -> float:
        return 1.0 if name[0] == "+" else -1.0

    def _power_on_reset(self):
        self._scales = None  # (accel LSB per m/s^2, gyro LSB per rad/s, temperature word) of the registers
        self.regs[:] = bytes(128)
        self.regs[PWR_MGMT_1] = SLEEP
        self.regs[WHO_AM_I] = self._who

    def _transaction(self, addr):
        self.transactions += 1
        if self.advance is not None and self.tw.i2c_read_seconds > 0:
            self.advance(self.tw.i2c_read_seconds)
        if addr != self.address or not self.online:
            raise _eremoteio()
        if self.tw.imu_bus_error_rate > 0 and self.rng.random() < self.tw.imu_bus_error_rate:
            self.errors_injected += 1
            raise _eremoteio()

    @property
    def sleeping(self) -> bool:
        return bool(self.regs[PWR_MGMT_1] & SLEEP)

    @property
    def gyro_range_dps(self) -> int:
        fs = (self.regs[GYRO_CONFIG] >> 3) & 3
        return {v: k for k, v in GYRO_FS_SEL.items()}[fs]

    @property
    def accel_range_g(self) -> int:
        fs = (self.regs[ACCEL_CONFIG] >> 3) & 3
        return {v: k for k, v in ACCEL_AFS_SEL.items()}[fs]

    @property
    def sample_rate_hz(self) -> float:
        base = 8000.0 if (self.regs[CONFIG] & 7) in (0, 7) else 1000.0
        return base / (1 + self.regs[SMPLRT_DIV])

    # -- smbus2 interface ---------------------------------------------------------------
    def write_byte_data(self, addr, reg, value):
        self._transaction(addr)
        value &= 0xFF
        self.writes.append((reg, value))
        if reg == PWR_MGMT_1 and value & DEVICE_RESET:
            self._power_on_reset()
            return
        if reg != WHO_AM_I:
            self.regs[reg] = value
            self._scales = None

    def read_byte_data(self, addr, reg):
        self._transaction(addr)
        return self.regs[reg]

    def read_i2c_block_data(self, addr, reg, length):
        self._transaction(addr)
        if reg == ACCEL_XOUT_H and length == BURST_LENGTH:
            self.burst_reads += 1
            self._fill_sample()
        return list(self.regs[reg:reg + length])

    def close(self):
        pass

    # -- the sensor -------------------------------------------------------------------
    def true_signals(self, theta, theta_d, theta_dd):
        """Specific force [m/s^2] and rate [rad/s] in the sensor's x, y, z (noise-free, bias-free)."""
        f_rad, f_tan, rate = specific_force_rate(theta, theta_d, theta_dd, self.imu.radius, self.g)
        acc = np.zeros(3)
        gyr = np.zeros(3)
        acc[self._axis_index(self.imu.radial_axis)] = self._sign(self.imu.radial_axis) * f_rad
        acc[self._axis_index(self.imu.tangential_axis)] = self._sign(self.imu.tangential_axis) * f_tan
        gyr[self._axis_index(self.imu.gyro_axis)] = self._sign(self.imu.gyro_axis) * rate
        return acc, gyr

    def _fill_sample(self):
        t = self.clock()
        if self.sleeping:  # asleep: the data registers hold zeros
            self.regs[ACCEL_XOUT_H:ACCEL_XOUT_H + BURST_LENGTH] = bytes(BURST_LENGTH)
            return
        walk = 0.0
        if self._t_last is not None and t > self._t_last and self.tw.gyro_bias_walk_dps > 0:
            walk = math.radians(self.tw.gyro_bias_walk_dps) * math.sqrt(t - self._t_last)
        self._t_last = t
        th, om, omd = self.source(t)
        # one call for the walk's, the accelerometer's and the gyro's draws: the same numbers,
        # in the same order, as one call of three each
        draws = self.rng.standard_normal(9 if walk > 0.0 else 6)
        if self._scales is None:
            self._scales = (ACCEL_LSB_PER_G[self.accel_range_g] / G0, GYRO_LSB_PER_DPS[self.gyro_range_dps] * 180.0 /
                            math.pi, _word((self.tw.temperature_c - TEMP_OFFSET_C) * TEMP_LSB_PER_C))
        ka, kg, temp = self._scales
        imu_sample_words(float(th), float(om), float(omd), self.imu.radius, self.g, self._axes, self._signs,
                         self.bias_accel, self.bias_gyro, draws, walk, self.tw.accel_noise,
                         math.radians(self.tw.gyro_noise_dps), ka, kg, temp, self._words)
        self.regs[ACCEL_XOUT_H:ACCEL_XOUT_H + BURST_LENGTH] = self._words.astype(">i2").tobytes()


class StaticSource:
    """A fixed true state (theta, theta_d, theta_dd) for unit tests of the driver."""

    def __init__(self, theta=0.0, theta_d=0.0, theta_dd=0.0):
        self.state = (theta, theta_d, theta_dd)

    def __call__(self, t):
        return self.state


# ----------------------------------------------------------------------------- servo fakes
class PigpioError(Exception):
    """What pigpio raises (``pigpio.error``)."""


class FakePigpio:
    """A ``pigpio.pi()`` connection: ``connected``, ``set/get_servo_pulsewidth``, ``stop``."""

    def __init__(self, connected: bool = True):
        self.connected = connected
        self.pulses: dict[int, int] = {}
        self.writes: list[tuple[int, int]] = []
        self.fail = False  # True: every call raises (the daemon died)

    def set_servo_pulsewidth(self, gpio, pulsewidth):
        if self.fail or not self.connected:
            raise PigpioError("pigpiod connection lost")
        if pulsewidth != 0 and not 500 <= pulsewidth <= 2500:
            raise PigpioError(f"GPIO {gpio}: bad pulsewidth {pulsewidth} (PI_BAD_PULSEWIDTH)")
        self.pulses[gpio] = int(pulsewidth)
        self.writes.append((gpio, int(pulsewidth)))

    def get_servo_pulsewidth(self, gpio):
        if self.fail:
            raise PigpioError("pigpiod connection lost")
        return self.pulses.get(gpio, 0)

    def stop(self):
        self.connected = False


def make_fake_pwm_tree(root: str | Path, chip: int = 0, npwm: int = 2, exported: bool = True) -> Path:
    """A sysfs PWM tree under ``root`` (``pwmchipN/{export,unexport,npwm}`` and, exported, ``pwmM/*``)."""
    root = Path(root)
    cd = root / f"pwmchip{chip}"
    cd.mkdir(parents=True, exist_ok=True)
    (cd / "export").write_text("")
    (cd / "unexport").write_text("")
    (cd / "npwm").write_text(f"{npwm}\n")
    if exported:
        for m in range(npwm):
            d = cd / f"pwm{m}"
            d.mkdir(exist_ok=True)
            for n, v in (("period", "0"), ("duty_cycle", "0"), ("enable", "0"), ("polarity", "normal")):
                (d / n).write_text(v + "\n")
    return root


def mock_pin_factory():
    """gpiozero's ``MockFactory`` with PWM-capable mock pins."""
    from gpiozero.pins.mock import MockFactory, MockPWMPin

    return MockFactory(pin_class=MockPWMPin)


def fake_servo_backend(servo, backend: str | None = None, tmpdir: str | Path | None = None):
    """``(backend, probe)``: the named backend on its fake hardware, and ``probe() -> pulse us or None``.

    The probe reads what the fake hardware holds, not what the backend believes it wrote.
    """
    backend = backend or servo.backend
    if backend == "pigpio":
        pi = FakePigpio()
        be = PigpioPwm(pi, servo.gpio)

        def probe():
            p = pi.pulses.get(servo.gpio, 0)
            return None if p == 0 else float(p)

        be.fake = pi
        return be, probe
    if backend == "rpi-hardware-pwm":
        if tmpdir is None:
            import tempfile

            tmpdir = tempfile.mkdtemp(prefix="acrolearn-sysfs-")
        root = make_fake_pwm_tree(Path(tmpdir) / "pwm", servo.pwm_chip, max(2, servo.pwm_channel + 1))
        be = SysfsPwm(servo.pwm_chip, servo.pwm_channel, servo.frame_us, root=root)
        d = be.dir

        def probe():
            if (d / "enable").read_text().strip() != "1":
                return None
            return int((d / "duty_cycle").read_text().strip()) / 1000.0

        be.fake = root
        return be, probe
    if backend == "gpiozero":
        factory = mock_pin_factory()
        be = GpiozeroPwm(servo.gpio, servo.pulse_min_us, servo.pulse_max_us, servo.frame_us, pin_factory=factory)
        pin = factory.pin(servo.gpio)

        def probe():
            st = pin.state
            return None if not st else float(st) * servo.frame_us

        be.fake = factory
        return be, probe
    raise ValueError(f"servo.backend: {backend!r}")
