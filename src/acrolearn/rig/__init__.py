"""The physical rig of the paper (Raspberry Pi 3B+, MPU-6050 on link 1, hobby servo at the elbow) and its digital twin.

Modules, by the flow of data: :mod:`.settings` (validated rig settings, ``rig-default.toml``),
:mod:`.mpu6050` (IMU driver on an smbus2-style bus), :mod:`.servo` (angle -> pulse map and the
``rpi-hardware-pwm`` / ``pigpio`` / ``gpiozero`` backends), :mod:`.fakes` (register-level fake
IMU, fake servo hardware), :mod:`.devices` (the device pair and the clocks chosen by the
settings), :mod:`.estimation` (gyro bias, complementary filter), :mod:`.twin` (the rig plant
behind the fake devices), :mod:`.runtime` (fixed-rate loop, learner, braking, safe stop,
resume), :mod:`.calibration` (c_exp), :mod:`.check` (bring-up), :mod:`.cli`.

Nothing here imports numba-only or hardware-only code at import time: with
``ACROLEARN_DISABLE_JIT=1`` the runtime is pure CPython + numpy/scipy, as on the Pi.
"""
