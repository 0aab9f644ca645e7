"""The fixed-step RK4 simulator of one ship: state, orders held over a step, actuators inside.

`Simulator(ship, env, dt, state).step(delta_order_rad, n_order_rps)` advances one step of `dt`:
the steering gear and shaft move by the exact solution of their rate-limited first-order ODEs
with the orders held (`plant_emulator.actuators`), and the classic 4-stage Runge-Kutta scheme
(as in the seed paper) integrates (u, v, r, north, east, psi) with the stages seeing delta and n
at t, t + dt/2 and t + dt. The yaw disturbance d(t) is evaluated at the step start and held.

Default dt is the ship's (`Ship.dt_default`: 0.1 s at full scale, Froude-scaled for models);
the default state is straight ahead at service speed with the self-propulsion rps.
"""

from __future__ import annotations

import math

from hil.wire.errors import UserError
from hil.wire.angles import wrap_2pi
from plant_emulator.actuators import actuator_response, rudder_target, shaft_target
from plant_emulator.environment import Environment
from plant_emulator.model import PlantState, make_rhs
from plant_emulator.propulsion import self_propulsion_rps
from plant_emulator.ships import Ship, load_ship


def initial_state(ship, speed_mps: float, heading_rad: float, north: float = 0.0, east: float = 0.0,
                  n_rps: float | None = None, t: float = 0.0) -> PlantState:
    """Straight ahead at `speed_mps` through the water, rudder amidships, shaft at `n_rps`
    (default: the self-propulsion rps for that speed)."""
    ship = load_ship(ship)
    n = self_propulsion_rps(ship, speed_mps) if n_rps is None else float(n_rps)
    return PlantState(t=float(t), north=float(north), east=float(east), psi=wrap_2pi(float(heading_rad)),
                      u=float(speed_mps), v=0.0, r=0.0, delta=0.0, n=n)


def _check_state(state: PlantState) -> None:
    for name in ("t", "north", "east", "psi", "u", "v", "r", "delta", "n"):
        value = getattr(state, name)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise UserError(f"plant state {name}: expected a finite number, got {value!r}")


class Simulator:
    """One ship, fixed-step RK4. `.state` is a fresh `PlantState`; `.t` the simulated time."""

    def __init__(self, ship, env: Environment | None = None, dt: float | None = None,
                 state: PlantState | None = None, faults=None):
        self.ship: Ship = load_ship(ship)
        self.faults = faults  # plant_emulator.faults.FaultSet: what the gear and engine do with the orders
        self.env = env if env is not None else Environment()
        if dt is None:
            dt = self.ship.dt_default
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
            raise UserError(f"time step dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self._rhs = make_rhs(self.ship, self.env)
        self.state = state if state is not None else initial_state(self.ship, self.ship.service_speed, 0.0)

    # state is kept as floats for speed; PlantState is built on demand
    @property
    def state(self) -> PlantState:
        st = self._state_obj
        if st is None:
            st = self._state_obj = PlantState(self._t0 + self._steps * self.dt, self._x[0], self._x[1], self._x[2],
                                              self._x[3], self._x[4], self._x[5], self._x[6], self._x[7],
                                              self.env.current_north, self.env.current_east)
        return st

    @state.setter
    def state(self, state: PlantState) -> None:
        _check_state(state)
        self._t0 = float(state.t)
        self._steps = 0
        self._x = [float(state.north), float(state.east), wrap_2pi(float(state.psi)), float(state.u),
                   float(state.v), float(state.r), float(state.delta), float(state.n)]
        self._state_obj = None

    @property
    def t(self) -> float:
        return self._t0 + self._steps * self.dt

    def step(self, delta_order_rad: float, n_order_rps: float) -> None:
        """Advance one step of dt with the rudder order (rad) and shaft order (rps) held."""
        if delta_order_rad != delta_order_rad or n_order_rps != n_order_rps:
            raise UserError(f"orders must be numbers, got rudder {delta_order_rad!r} rad, shaft {n_order_rps!r} rps")
        ship = self.ship
        dt = self.dt
        x = self._x
        north, east, psi, u, v, r, delta, n = x
        rate, tc, gain = ship.rudder_rate, ship.rudder_time_constant, ship.rudder_gain
        t = self._t0 + self._steps * self.dt  # self.t, once
        faults = self.faults if self.faults else None  # a FaultSet's truth asked once (its faults are fixed)
        if faults is not None:
            delta_order_rad, n_order_rps, factor = faults.actuators(t, delta_order_rad, n_order_rps, delta,
                                                                    ship.rudder_limit)
            rate *= factor
        d_tgt = rudder_target(ship, delta_order_rad, delta)
        if faults is not None and faults.stuck(t):
            d_tgt = delta  # jammed: not even the dead band's creep
        n_tgt = shaft_target(ship, n_order_rps)
        h = 0.5 * dt
        d_half = actuator_response(delta, d_tgt, h, rate, tc, gain)
        d_end = actuator_response(delta, d_tgt, dt, rate, tc, gain)
        srate, stc = ship.shaft_rate_limit, ship.shaft_time_constant
        n_half = actuator_response(n, n_tgt, h, srate, stc, 1.0)
        n_end = actuator_response(n, n_tgt, dt, srate, stc, 1.0)
        yd = self.env.yaw_disturbance
        nd = float(yd(t)) if yd is not None else 0.0
        f = self._rhs
        k1 = f(u, v, r, psi, delta, n, nd)
        k2 = f(u + h * k1[0], v + h * k1[1], r + h * k1[2], psi + h * k1[5], d_half, n_half, nd)
        k3 = f(u + h * k2[0], v + h * k2[1], r + h * k2[2], psi + h * k2[5], d_half, n_half, nd)
        k4 = f(u + dt * k3[0], v + dt * k3[1], r + dt * k3[2], psi + dt * k3[5], d_end, n_end, nd)
        s = dt / 6.0
        x[0] = north + s * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        x[1] = east + s * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        x[2] = wrap_2pi(psi + s * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]))
        x[3] = u + s * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        x[4] = v + s * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        x[5] = r + s * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        x[6] = d_end
        x[7] = n_end
        self._steps += 1
        self._state_obj = None

    def run(self, duration: float, delta_order_rad: float, n_order_rps: float) -> PlantState:
        """Step for `duration` seconds (rounded to whole steps) with constant orders."""
        for _ in range(int(round(duration / self.dt))):
            self.step(delta_order_rad, n_order_rps)
        return self.state
