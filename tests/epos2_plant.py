"""What the driver-vs-emulator tests share: a plant standing in for the sim, the EPOS2 emulator
on a pseudo-terminal (tests/test_emulator_epos2_link.py, tests/test_hil_transports.py)."""

import contextlib
import threading

from robbit_sim.emulators.epos2_emulator import Epos2Emulator


class Plant:
    """Stands in for the sim: records current commands, supplies feedback."""

    def __init__(self, position=100_000, velocity=-1500):
        self.lock = threading.Lock()
        self.commands = []
        self.position, self.velocity = position, velocity

    def on_current_setpoint(self, current_ma):
        with self.lock:
            self.commands.append(current_ma)

    def feedback(self):
        with self.lock:
            last = self.commands[-1] if self.commands else 0
            return self.position, self.velocity, last

    @property
    def last(self):
        with self.lock:
            return self.commands[-1] if self.commands else None


@contextlib.contextmanager
def running_epos2(plant: Plant, tmp_path):
    """The EPOS2 emulator on a pty under tmp_path, wired to the plant, with short timeouts."""
    emu = Epos2Emulator(
        plant.on_current_setpoint,
        plant.feedback,
        link=str(tmp_path / 'epos2'),
        frame_timeout=0.02,
        ack_timeout=0.02,
    )
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()
