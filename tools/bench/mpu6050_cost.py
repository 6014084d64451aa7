"""Benchmark: cost of the register-level MPU-6050 model against the paper
profile's PaperImu, measured side by side in one run (interleaved chunks, so
machine load affects both). 60 s at 1 kHz: update + 14-byte burst read.

    python tools/bench/mpu6050_cost.py
"""
import time

from hil_sim.mpu6050 import Mpu6050Device, wake_and_configure
from hil_sim.sensors import PaperImu


def main():
    dev = Mpu6050Device(seed=1)
    wake_and_configure(dev)
    ref = PaperImu()
    state = (0.0, 0.0, 0.0, 0.1, 0.0, 0.05, 0.0, 0.0, 0.0)
    acc = (0.1, 0.0, 0.2)
    t_dev = t_ref = 0.0
    for chunk in range(6):
        t0 = time.perf_counter()
        for k in range(chunk * 10000, (chunk + 1) * 10000):
            dev.update(k * 1e-3, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
            dev.i2c_read(0x3B, 14)
        t1 = time.perf_counter()
        for k in range(chunk * 10000, (chunk + 1) * 10000):
            ref.sample(k, state, acc)
        t_ref += time.perf_counter() - t1
        t_dev += t1 - t0
    print(f"Mpu6050Device 60 s at 1 kHz: {t_dev:.3f} s; PaperImu: {t_ref:.3f} s; ratio {t_dev / t_ref:.2f}x")


if __name__ == "__main__":
    main()
