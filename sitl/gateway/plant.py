"""The SITL plant behind a gateway: the motors take the pulses the gateway drives, not the daemon's commands.

With these sources the daemon's motor commands leave through the real driver
(:class:`fcd.gateway.driver.GatewayDriver`) and codec onto a pty, and the plant
is fed with what the simulated gateway outputs, as the ESCs would be: its
arming, its failsafe, its frame losses all reach the plant.  The battery
voltage of :mod:`sitl.plant.battery` goes to the gateway's A0 pin and comes back to
the daemon in telemetry.

Clocking
    :class:`EmulatedGatewayPlant` steps the Python emulator
    (:class:`sitl.gateway.emulator.PtyGateway`) with the plant's simulated time,
    once per control period, so lockstep, any speedup and real time all give the
    same gateway timing in simulated time; the failsafe trip splits the plant's
    step at its exact instant.  In lockstep it waits (at most
    ``PtyGateway.lockstep_wait_s`` of wall time) for the pty's bytes in flight,
    so no frame slips into a later period.
    :class:`GatewayProcessPlant` follows a gateway that runs in its own process
    in real time (the sketch on simavr, ``gwsim --pty``, or
    ``python -m sitl.gateway.emulator --pty``): the daemon must run in real time
    too (``--speedup 1``), and the plant holds the outputs last reported for each
    control period.
    :class:`TelemetryFedPlant` is for a real gateway on the bench (an Arduino
    with its ESCs, propellers off): the plant takes the outputs the board
    reports in its telemetry, 20 times a second, in real time.
"""

from __future__ import annotations

import numpy as np

from fcd.capabilities import KnowsPlantTruth
from fcd.gateway.codec import PULSE_MIN_US
from fcd.messages import SensorSample
from sitl.plant.battery import Battery
from sitl.gateway.emulator import PtyGateway, battery_adc_of_volts
from sitl.simulation import Simulation

__all__ = ["commands_of_pulses", "EmulatedGatewayPlant", "GatewayProcessPlant", "TelemetryFedPlant"]


def commands_of_pulses(pulse_us) -> np.ndarray:
    """The plant's 0..255 motor commands for four ESC pulse widths [us] (1000 stop, 2000 full).

    Examples
    --------
    >>> commands_of_pulses((1000, 1500, 2000, 0)).tolist()
    [0.0, 127.5, 255.0, 0.0]
    """
    return np.clip((np.asarray(pulse_us, dtype=float) - PULSE_MIN_US) * 255.0 / 1000.0, 0.0, 255.0)


class _PlantSource(KnowsPlantTruth):
    """What both sources share: the plant, its sensors, the battery and the failed-sensor set."""

    def __init__(self, simulation: Simulation, period_s: float, battery: Battery | None) -> None:
        self.simulation = simulation
        self.period_s = period_s
        self.battery = battery or Battery()
        self.failed_sensors: set[type] = set()
        self._started = False

    def now_s(self) -> float:
        return self.simulation.time_s

    def truth(self):
        """The plant's truth now (:class:`fcd.messages.PlantTruth`)."""
        return self.simulation.plant.truth()

    def _feed(self, pulse_us) -> None:
        self.simulation.plant.set_motor_commands(commands_of_pulses(pulse_us))

    def _drain(self, duration_s: float) -> None:
        self.battery.drain(float(np.sum(self.simulation.plant.truth().motor_force_n)), duration_s)

    def _keep(self, samples: list[SensorSample]) -> list[SensorSample]:
        return [s for s in samples if type(s) not in self.failed_sensors]


class EmulatedGatewayPlant(_PlantSource):
    """The plant fed by an in-process gateway emulator on a pty, in simulated time.

    Parameters
    ----------
    simulation : Simulation
    period_s : float
        The control period: how far each :meth:`read` advances [s].
    gateway : PtyGateway
        Its clock is the plant's: gateway milliseconds since this source was made.
    battery : Battery, optional
    lockstep : bool
        Wait for the pty's bytes in flight (the daemon runs periods back to back).
    """

    def __init__(self, simulation: Simulation, period_s: float, gateway: PtyGateway,
                 battery: Battery | None = None, lockstep: bool = False) -> None:
        super().__init__(simulation, period_s, battery)
        self.gateway = gateway
        self.lockstep = lockstep
        self._epoch_s = simulation.time_s

    def gateway_ms(self, t_s: float | None = None) -> int:
        """The gateway's clock [ms] at simulated time ``t_s`` [s] (now by default)."""
        return round(((self.simulation.time_s if t_s is None else t_s) - self._epoch_s) * 1000.0)

    def read(self) -> list[SensorSample]:
        sim, gateway = self.simulation, self.gateway
        emulator = gateway.emulator
        emulator.battery_adc = battery_adc_of_volts(self.battery.voltage_v)
        now_ms = self.gateway_ms()
        if not self._started:
            self._started = True
            gateway.tick(now_ms, wait=self.lockstep)
            self._feed(emulator.pulse_us)
            return self._keep(sim.advance(0.0))
        gateway.receive(now_ms, wait=self.lockstep)  # what the host sent last period, taken at once
        gateway.tick(now_ms)
        end_ms = now_ms + round(self.period_s * 1000.0)
        samples: list[SensorSample] = []
        while True:
            self._feed(emulator.pulse_us)
            due = emulator.failsafe_due_ms()
            if due is not None and now_ms < due < end_ms:  # the failsafe trips inside this period
                samples += sim.advance((due - self.gateway_ms()) / 1000.0)
                gateway.tick(due)
                continue
            samples += sim.advance((end_ms - self.gateway_ms()) / 1000.0)
            break
        self._drain(self.period_s)
        gateway.tick(end_ms, wait=self.lockstep)
        return self._keep(samples)

    def close(self) -> None:
        self.gateway.close()


class GatewayProcessPlant(_PlantSource):
    """The plant fed by a gateway in another process, in real time (simavr or the emulator process).

    Parameters
    ----------
    simulation : Simulation
    period_s : float
    gateway : sitl.gateway.mcu.PtyMcu
        Started with ``record_path`` if it must outlive the daemon.
    battery : Battery, optional
    """

    def __init__(self, simulation: Simulation, period_s: float, gateway, battery: Battery | None = None) -> None:
        super().__init__(simulation, period_s, battery)
        self.gateway = gateway
        self._pin_mv: int | None = None

    def read(self) -> list[SensorSample]:
        state = self.gateway.latest
        self._feed(state.pulse_us if state is not None else (PULSE_MIN_US,) * 4)
        samples = self.simulation.advance(self.period_s if self._started else 0.0)
        self._started = True
        self._drain(self.period_s)
        pin_mv = max(0, min(5000, round(self.battery.voltage_v * 250.0)))  # the divider: a quarter
        if self._pin_mv is None or abs(pin_mv - self._pin_mv) >= 5:
            self._pin_mv = pin_mv
            self.gateway.set_battery_pin_mv(pin_mv)
        return self._keep(samples)

    def close(self) -> None:
        self.gateway.close()


class TelemetryFedPlant(_PlantSource):
    """The plant fed with the outputs a real gateway reports in its telemetry (hardware in the loop).

    Parameters
    ----------
    simulation : Simulation
    period_s : float
    battery : Battery, optional
        Drained by the plant's thrust, but not what the daemon sees: the battery
        voltage comes from the board's own A0 pin.

    Notes
    -----
    Telemetry comes every 50 ms, so the plant sees the outputs up to 50 ms late,
    held between reports: enough to watch the whole chain work, arming and
    failsafes included, not a model of the real vehicle's dynamics.  Set
    :attr:`driver` (the :class:`~fcd.gateway.driver.GatewayDriver` reading the
    board) before the first :meth:`read`.
    """

    def __init__(self, simulation: Simulation, period_s: float, battery: Battery | None = None) -> None:
        super().__init__(simulation, period_s, battery)
        self.driver = None

    def read(self) -> list[SensorSample]:
        telemetry = self.driver.telemetry if self.driver is not None else None
        self._feed(telemetry.pulse_us if telemetry is not None else (PULSE_MIN_US,) * 4)
        samples = self.simulation.advance(self.period_s if self._started else 0.0)
        self._started = True
        self._drain(self.period_s)
        return self._keep(samples)

    def close(self) -> None:
        pass
