"""MAPC scenario files (``kind = "mapc"``): the settings of the paper-002 experiments, checked.

The experiments themselves: :mod:`controllers.experiments.mapc`; the criteria of the paper's
claims: :mod:`controllers.experiments.mapc_claims`.

Scenario file format (every key is checked; unknown keys are errors)::

    kind = "mapc"
    [experiment]  name, title, samples, seeds, sae_window = [first, last], notes = [...]
    [plant]       kind = "polynomial": A, B, delay, C, D, F, noise_variance,
                  [plant.pulses] times, values, random_std      (A y = B u(t-k) + r, F r = C/D e)
                  kind = "lags": gain, time_constants, Ts        (ZOH of first-order lags in series)
    [setpoint]    kind = "square": high, low, half_period ; kind = "constant": value
    [[controller]] name, label, figure, plot_input, kind = "mapc" | "gpc",
                  model = "plant" or A, B (and delay), N1, N2, Nu, lambda, alpha, u_min, u_max;
                  mapc: [controller.disturbance] case, C, D, F, Rw, Rv, P0, kalman, kalman_sweeps,
                        residual_order, residual_P0, residual_forgetting;
                        [controller.adaptation] na, nb, theta0, P0, forgetting, data_filter,
                        stable_radius, normalise, dead_zone, trace_max, reset_below, reset_every,
                        reset_to;
                        [controller.commissioning] samples, amplitude, signal (seed = run seed);
                  gpc:  T, estimate_C, c_radius, P0, forgetting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from controllers.adaptive.classical_gpc import ClassicalGPC
from controllers.adaptive.mapc import MAPC, Adaptation, Commissioning, DisturbanceModel
from controllers.numerics.polynomial import Polynomial
from modelgen.tomltable import REQUIRED, ScenarioError, TomlTable

from controllers.experiments.scenario_file import (check_horizon, check_kind, check_log_size, check_samples, check_signal,
                                                   read_name, read_scenario_file)

__all__ = ["KIND", "ExperimentError", "PlantSpec", "SetpointSpec", "ControllerSpec", "ExperimentSpec",
           "parse_experiment", "load_experiment", "make_controller"]

#: The scenario kind this module reads.
KIND = "mapc"


class ExperimentError(ScenarioError):
    """A paper-002 scenario file that cannot be used: names the file, the key and the reason.

    A :class:`modelgen.tomltable.ScenarioError`, so the command line reports it like any bad
    scenario file (one line, exit status 2).
    """


# ------------------------------------------------------------------------------------------------
# reading the scenario file
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlantSpec:
    """The simulated process.

    ``kind = "polynomial"``: ``A y = B u(t-k) + r``, ``F r = (C / D) e`` (eqs 1-2), ``e`` white noise
    of variance ``noise_variance`` and/or isolated pulses. ``kind = "lags"``: ``gain`` over first-order
    lags in series with the given time constants, zero-order hold over ``Ts``.
    """

    kind: str
    A: tuple = (1.0,)
    B: tuple = (0.0,)
    delay: int = 0
    C: tuple = (1.0,)
    D: tuple = (1.0,)
    F: tuple = (1.0,)
    noise_variance: float = 0.0
    pulse_times: tuple = ()
    pulse_values: tuple = ()
    pulse_random_std: float = 0.0
    gain: float = 1.0
    time_constants: tuple = ()
    Ts: float = 1.0


@dataclass(frozen=True)
class SetpointSpec:
    kind: str
    high: float = 1.0
    low: float = 0.0
    half_period: int = 50
    value: float = 0.0

    def at(self, t: int) -> float:
        if self.kind == "constant":
            return self.value
        return self.high if (t // self.half_period) % 2 == 0 else self.low

    def plateaus(self, samples: int) -> list[tuple[int, int, float]]:
        """``(start, end, step)`` of each constant stretch; ``step`` from the previous level (0 at rest)."""
        out, start, prev = [], 0, 0.0
        for t in range(1, samples + 1):
            if t == samples or self.at(t) != self.at(start):
                out.append((start, t, abs(self.at(start) - prev)))
                prev = self.at(start)
                start = t
        return out


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    label: str
    figure: int | None
    plot_input: bool
    kind: str
    settings: dict  # keyword arguments of MAPC / ClassicalGPC, without the per-run seed
    commissioning: dict | None


@dataclass(frozen=True)
class ExperimentSpec:
    file: str
    name: str
    title: str
    samples: int
    seeds: int
    sae_window: tuple[int, int]
    notes: tuple
    plant: PlantSpec
    setpoint: SetpointSpec
    controllers: tuple
    raw: dict


def _poly_key(s: TomlTable, name: str, default) -> tuple:
    value = s.numbers(name, default)
    try:
        Polynomial(value, name)
    except ValueError as exc:
        raise s.error(name, str(exc)) from None
    return tuple(value)


def _plant(s: TomlTable) -> PlantSpec:
    kind = s.string("kind", choices=("polynomial", "lags"))
    if kind == "polynomial":
        pulses = s.table("pulses", default=None)
        times, values, rstd = (), (), 0.0
        if pulses is not None:
            t = pulses.raw("times")
            if not isinstance(t, list) or not t or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in t):
                raise pulses.error("times", f"expected a list of sample indices >= 0, got {t!r}")
            times = tuple(t)
            values = tuple(pulses.numbers("values", length=len(times)))
            rstd = pulses.number("random_std", 0.0, minimum=0.0)
            pulses.done()
        spec = PlantSpec(
            kind=kind,
            A=_poly_key(s, "A", REQUIRED),
            B=_poly_key(s, "B", REQUIRED),
            delay=s.integer("delay", 0, minimum=0),
            C=_poly_key(s, "C", [1.0]),
            D=_poly_key(s, "D", [1.0]),
            F=_poly_key(s, "F", [1.0]),
            noise_variance=s.number("noise_variance", 0.0, minimum=0.0),
            pulse_times=times,
            pulse_values=values,
            pulse_random_std=rstd,
        )
        if spec.A[0] != 1.0:
            raise s.error("A", f"must be monic (first coefficient 1), got {list(spec.A)}")
        if spec.B[0] != 0.0:
            raise s.error("B", f"must be strictly proper (first coefficient 0), got {list(spec.B)}")
        for name in ("C", "D", "F"):
            if getattr(spec, name)[0] != 1.0:
                raise s.error(name, f"must be monic (first coefficient 1), got {list(getattr(spec, name))}")
        if not Polynomial(spec.D).is_stable():
            raise s.error("D", f"must be stable (roots |z| < 1), got {list(spec.D)}")
    else:
        tc = s.numbers("time_constants")
        if any(x <= 0 for x in tc):
            raise s.error("time_constants", f"expected positive time constants, got {tc}")
        spec = PlantSpec(kind=kind, gain=s.number("gain", 1.0), time_constants=tuple(tc), Ts=s.number("Ts", positive=True))
    s.done()
    return spec


def _setpoint(s: TomlTable) -> SetpointSpec:
    kind = s.string("kind", choices=("square", "constant"))
    if kind == "square":
        spec = SetpointSpec(kind, high=check_signal(s, "high", s.number("high")),
                            low=check_signal(s, "low", s.number("low")), half_period=s.integer("half_period", minimum=1))
    else:
        spec = SetpointSpec(kind, value=check_signal(s, "value", s.number("value")))
    s.done()
    return spec


_ROBUSTNESS_KEYS = ("normalise", "dead_zone", "trace_max", "reset_below", "reset_every", "reset_to")


def _controller(s: TomlTable, plant: PlantSpec) -> ControllerSpec:
    name = read_name(s)
    label = s.string("label", name)
    figure = s.integer("figure", None, minimum=1)
    plot_input = s.boolean("plot_input", figure in (3, 4, 5))
    kind = s.string("kind", choices=("mapc", "gpc"))
    if s.has("model"):
        s.string("model", choices=("plant",))
        if plant.kind != "polynomial":
            raise s.error("model", "model = 'plant' needs a polynomial plant; give A and B")
        if s.has("A") or s.has("B"):
            raise s.error("model", "give model = 'plant' or A and B, not both")
        A, B, delay = plant.A, plant.B, plant.delay
    else:
        A = _poly_key(s, "A", REQUIRED)
        B = _poly_key(s, "B", REQUIRED)
        delay = s.integer("delay", 0, minimum=0)
    settings: dict = dict(
        N1=s.integer("N1", 1, minimum=1),
        N2=check_horizon(s, "N2", s.integer("N2", minimum=1)),
        Nu=s.integer("Nu", 1, minimum=1),
        lam=s.number("lambda", 0.0, minimum=0.0),
        alpha=s.number("alpha", 0.0, minimum=0.0),
    )
    commissioning = None
    if kind == "mapc":
        settings.update(A=A, B=B, delay=delay)
        u_min = s.number("u_min", -math.inf) if s.has("u_min") else -math.inf
        u_max = s.number("u_max", math.inf) if s.has("u_max") else math.inf
        if math.isfinite(u_min) or math.isfinite(u_max):
            settings["u_limits"] = (u_min, u_max)
        d = s.table("disturbance", default=None)
        if d is not None:
            dkw = dict(case=d.integer("case", 1))
            for key in ("C", "D", "F"):
                if d.has(key):
                    dkw[key] = _poly_key(d, key, REQUIRED)
            for key in ("Rw", "Rv", "P0", "residual_P0", "residual_forgetting"):
                if d.has(key):
                    dkw[key] = d.number(key)
            if d.has("kalman"):
                dkw["kalman"] = d.string("kalman")
            if d.has("kalman_sweeps"):
                dkw["kalman_sweeps"] = d.integer("kalman_sweeps", minimum=1)
            if d.has("residual_order"):
                dkw["residual_order"] = d.integer("residual_order")
            d.done()
            settings["disturbance"] = DisturbanceModel(**dkw)
        a = s.table("adaptation", default=None)
        if a is not None:
            akw: dict = dict(na=a.integer("na", minimum=0), nb=a.integer("nb", minimum=1))
            if a.has("theta0"):
                akw["theta0"] = tuple(a.numbers("theta0", length=akw["na"] + akw["nb"]))
            akw["P0"] = a.number("P0", 1.0, positive=True)
            akw["forgetting"] = a.number("forgetting", 1.0, positive=True)
            akw["data_filter"] = a.string("data_filter", "FD", choices=("FD", "none"))
            if a.has("stable_radius"):
                akw["stable_radius"] = a.number("stable_radius", positive=True)
            rob = {}
            for key in _ROBUSTNESS_KEYS:
                if a.has(key):
                    rob[key] = a.boolean(key) if key == "normalise" else (
                        a.integer(key, minimum=1) if key == "reset_every" else a.number(key, minimum=0.0)
                    )
            akw["robustness"] = rob
            a.done()
            settings["adaptation"] = Adaptation(**akw)
        c = s.table("commissioning", default=None)
        if c is not None:
            commissioning = dict(
                samples=c.integer("samples", minimum=0),
                amplitude=c.number("amplitude", 1.0, minimum=0.0),
                signal=c.string("signal", "prbs", choices=("prbs", "uniform", "gaussian")),
            )
            c.done()
    else:
        settings.update(A=A, B=B if delay == 0 else tuple(Polynomial(B).shift(delay).coefficients))
        if s.has("T"):
            settings["T"] = _poly_key(s, "T", REQUIRED)
        settings["estimate_C"] = s.integer("estimate_C", 0, minimum=0)
        settings["c_radius"] = s.number("c_radius", 0.99, positive=True)
        settings["P0"] = s.number("P0", 1.0, positive=True)
        settings["forgetting"] = s.number("forgetting", 1.0, positive=True)
    s.done()
    spec = ControllerSpec(name, label, figure, plot_input, kind, settings, commissioning)
    try:  # surface bad settings now, with the key that holds them
        make_controller(spec, seed=0)
    except ValueError as exc:
        raise ExperimentError(s.file, s.path, str(exc)) from None
    return spec


def parse_experiment(data: dict, file: str | Path = "<experiment>") -> ExperimentSpec:
    """Validate the contents of a scenario file (a dict from ``tomllib``)."""
    file = str(file)
    top = TomlTable(file, "", data, error=ExperimentError)
    check_kind(top, KIND)
    e = top.table("experiment")
    name = read_name(e)
    title = e.string("title", name)
    samples = check_samples(e, "samples", e.integer("samples", minimum=1))
    seeds = e.integer("seeds", 1, minimum=1)
    window = e.raw("sae_window", [0, samples - 1])
    if (
        not isinstance(window, list) or len(window) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in window)
        or not 0 <= window[0] <= window[1] < samples
    ):
        raise e.error("sae_window", f"expected [first, last] sample indices with 0 <= first <= last < {samples}, got {window!r}")
    notes = tuple(e.strings("notes", []))
    e.done()
    plant = _plant(top.table("plant"))
    setpoint = _setpoint(top.table("setpoint"))
    controllers = tuple(_controller(c, plant) for c in top.tables("controller"))
    names = [c.name for c in controllers]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise top.error("controller", f"controller names must be unique, repeated: {dup}")
    if plant.pulse_times and max(plant.pulse_times) >= samples:
        raise ExperimentError(file, "plant.pulses.times", f"pulses must lie before sample {samples}")
    top.done()
    check_log_size(e, "seeds", samples, 3, seeds * len(controllers))  # w, y, u of every run are kept
    return ExperimentSpec(
        file=file, name=name, title=title, samples=samples, seeds=seeds, sae_window=(window[0], window[1]),
        notes=notes, plant=plant, setpoint=setpoint, controllers=controllers, raw=data,
    )


def load_experiment(name_or_path: str | Path) -> ExperimentSpec:
    """Read a shipped experiment by name (``scenarios/<name>.toml``) or a scenario file by path."""
    path, data = read_scenario_file(name_or_path, KIND, error=ExperimentError)
    return parse_experiment(data, path)


def make_controller(spec: ControllerSpec, seed: int):
    kw = dict(spec.settings)
    if spec.kind == "gpc":
        return ClassicalGPC(kw.pop("A"), kw.pop("B"), **kw)
    if spec.commissioning is not None:
        kw["commissioning"] = Commissioning(seed=seed, **spec.commissioning)
    return MAPC(kw.pop("A"), kw.pop("B"), **kw)


