"""The hardware control step over the XL-320 emulator on a pseudo-terminal (``make bench``).

One control step of the authors' timing (spec section 1.4) is a Sync Write of the six goals and a Sync Read of
addresses 37..50 of the six motors, through ``imgep.hardware.ergojr.ErgoJr``; it must fit well inside the 0.15 s
control period. The emulator answers at once, so a real bus adds the motors' return delays (500 µs each by
default) and the USB adapter's latency (16 ms with an FTDI's default latency timer).
"""

from __future__ import annotations

import time

import numpy as np

from imgep.hardware.dxl.bus import Bus
from imgep.hardware.dxl.emulator import PtyEmulator
from imgep.hardware.ergojr import ErgoJr

PERIOD_S = 0.15  # the authors' control period


def control_steps(steps: int = 500, seed: int = 0) -> np.ndarray:
    """Seconds each of ``steps`` control steps took: set_goals then read_state, (steps,)."""
    rng = np.random.default_rng(seed)
    with PtyEmulator() as emu, Bus(emu.port) as bus:
        arm = ErgoJr(bus)
        arm.connect()
        arm.torque(True)
        times = np.empty(steps)
        for k in range(steps):
            goals = rng.uniform(-30.0, 30.0, 6)
            start = time.perf_counter()
            arm.set_goals(goals)
            arm.read_state()
            times[k] = time.perf_counter() - start
        arm.relax()
    return times


def main() -> None:
    ms = 1000.0 * control_steps()
    print(f"{'control step over the pty emulator':40s} mean {ms.mean():.2f} ms, p99 {np.percentile(ms, 99):.2f} ms, "
          f"max {ms.max():.2f} ms: {ms.mean() / (1000 * PERIOD_S):.1%} of the 0.15 s period")  # fmt: skip


if __name__ == "__main__":
    main()
