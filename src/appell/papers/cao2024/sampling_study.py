"""How fast must the loop run: success and settling time over sample rate, delay and sensor noise (issue #24).

A scenario (Table 3 set 2 by default: theta0 = gamma0 = psi0 = 8 deg at v* = 5 m/s, the PD
gains (72)) is run with its law sampled (:class:`appell.control.Sampled`, the ``[sampling]``
section) at every ``(rate, delay samples)`` of a grid, for every sensor-noise scale, as sweeps
on Dask (:func:`appell.sweep.run_sweep`, resumable like the other studies). Each run's step is
the largest one <= 1 ms that divides its sample period (the scenario's ``[solver] dt`` is
dropped). A run *succeeds* when it finishes and settles within the sweep's band (the other
studies' rule, :func:`~appell.papers.cao2024.studies.success`). The figure shows, per noise
scale, the settling time against the rate for each delay, the failures marked, with the
lowest stable rate of the exact discretization of the linearized loop
(:func:`appell.analysis.minimum_sample_rate`) drawn for each delay.

The sensor-noise scale multiplies the noise of the scenario's sensors (``[sensors]``) and
estimator (``[estimator]``): a section that offers it has a ``noise_scaled(scale)`` method
returning the scaled section. A scale other than 1 on a scenario whose law sees the true
state (no such section) is refused: there is no noise to scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.papers.cao2024.studies import StudyResult

__all__ = ["DEFAULT_DELAYS", "default_rates", "noise_scaled", "sample_rate", "sample_rate_spec"]

#: Samples of delay of the default grid.
DEFAULT_DELAYS = (0, 1, 2)
#: Sections whose noise a noise scale multiplies (each through its ``noise_scaled(scale)``).
NOISE_SECTIONS = ("sensors", "estimator")


def default_rates(n: int = 12, low: float = 100.0, high: float = 2000.0) -> tuple[float, ...]:
    """``n`` sample rates (Hz) spaced geometrically from ``low`` to ``high``, whole hertz.

    Parameters
    ----------
    n : int, optional
        Number of rates.
    low, high : float, optional
        The lowest and the highest rate (Hz).
    """
    if n < 1:
        raise InvalidInputError(f"n={n}: need at least one rate")
    return tuple(sorted({float(round(f)) for f in np.geomspace(low, high, n)}))


def _scenario_data(scenario: str) -> dict[str, Any]:
    """The scenario file's table, without its ``[solver] dt`` (each rate takes its own step)."""
    from appell.scenario import load_scenario, read_toml, resolve_input_file, shipped_scenarios

    load_scenario(scenario)  # the file's own validation, with its one-line errors
    data = dict(read_toml(resolve_input_file(scenario, shipped_scenarios(), "scenario")))
    data.get("solver", {}).pop("dt", None)
    data.pop("output", None)
    data.pop("description", None)
    data.pop("sampling", None)  # the grid sets it
    return data


def noise_scaled(base: Any, scale: float) -> Any:
    """The scenario with its sensors' (and estimator's) noise multiplied by ``scale``.

    Parameters
    ----------
    base : Scenario
        The study's base scenario.
    scale : float
        Noise scale (> 0; 1 leaves the scenario as it is).

    Raises
    ------
    InvalidInputError
        A scale that is not positive and finite, or a scale other than 1 for a scenario with
        no noise to scale (no ``[sensors]`` / ``[estimator]`` that offers ``noise_scaled``).
    """
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
        raise InvalidInputError(f"noise scale {scale!r} must be a positive finite number (1: the sensors as given)")
    if scale == 1.0:
        return base
    update = {}
    for name in NOISE_SECTIONS:
        section = getattr(base, name, None)
        scaled = getattr(section, "noise_scaled", None)
        if scaled is not None:
            update[name] = scaled(float(scale))
    if not update:
        raise InvalidInputError(
            f"noise scale {scale:g} multiplies the sensors' noise, but the scenario has no [sensors] or [estimator] "
            "section (its law sees the true state): use noise scale 1, or give the scenario sensors and an estimator"
        )
    return base.model_copy(update=update)


def sample_rate_spec(
    scenario: str = "table3-set2",
    rates: Sequence[float] | None = None,
    delays: Sequence[int] = DEFAULT_DELAYS,
    noise_scale: float = 1.0,
    t_final: float | None = None,
) -> Any:
    """The sweep of one noise scale: ``sampling.rate_hz`` x ``sampling.delay_samples`` on the scenario.

    Parameters
    ----------
    scenario : str, optional
        A scenario file or shipped name.
    rates : sequence of float, optional
        Sample rates (Hz); :func:`default_rates` by default.
    delays : sequence of int, optional
        Samples of delay.
    noise_scale : float, optional
        Multiplies the sensors' noise (:func:`noise_scaled`).
    t_final : float, optional
        Duration of each run (s); the scenario's by default.
    """
    from appell.scenario import Scenario
    from appell.sweep import spec_from_dict

    rates = tuple(float(r) for r in (rates if rates is not None else default_rates()))
    delays = tuple(delays)
    for d in delays:
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise InvalidInputError(f"delay {d!r}: give whole numbers of samples >= 0")
    if not rates or not delays:
        raise InvalidInputError("the study needs at least one rate and one delay")
    data = _scenario_data(scenario)
    if t_final is not None:
        data.setdefault("solver", {})["t_final"] = float(t_final)
    base = noise_scaled(Scenario.model_validate({**data, "sampling": {"rate_hz": rates[0]}}), noise_scale)
    dump = base.model_dump(exclude={"output", "description"})  # without dt: each rate takes its own step
    return spec_from_dict(
        {
            "name": f"sample-rate-noise-{noise_scale:g}",
            "kind": "simulate",
            "base": dump,
            "axes": {
                "sampling.rate_hz": {"values": list(rates)},
                "sampling.delay_samples": {"values": [int(d) for d in delays]},
            },
            "chunk_size": max(1, len(delays)),
        }
    )


def sample_rate(
    out: str | Path,
    *,
    scenario: str = "table3-set2",
    grid: int | None = None,
    rates: Sequence[float] | None = None,
    delays: Sequence[int] = DEFAULT_DELAYS,
    noise_scales: Sequence[float] = (1.0,),
    fine: bool = False,
    t_final: float | None = None,
    **options: Any,
) -> StudyResult:
    """Success and settling time over (sample rate, delay samples, sensor-noise scale) on Dask.

    Parameters
    ----------
    out : str or Path
        Output folder: ``noise-<scale>/`` (datasets), ``sample_rate.png/.svg``, ``summary.json``.
    scenario : str, optional
        A scenario file or shipped name (Table 3 set 2 by default).
    grid : int, optional
        Number of rates from 100 Hz to 2 kHz (default 12; 40 with ``fine``).
    rates : sequence of float, optional
        The rates (Hz), in place of ``grid``.
    delays : sequence of int, optional
        Samples of delay (default 0, 1, 2; 0 to 3 with ``fine``).
    noise_scales : sequence of float, optional
        Sensor-noise scales (default 1: the scenario as given); see :func:`noise_scaled`.
    fine : bool, optional
        The finer grid.
    t_final : float, optional
        Duration of each run (s); the scenario's by default.
    **options
        Passed to :func:`~appell.sweep.run_sweep` (``scheduler``, ``n_workers``, ``progress``).

    Returns
    -------
    StudyResult
        ``summary["delays"][d]`` gives, per noise scale, the lowest rate whose run succeeds and
        above which every run of the grid does, beside the linear minimum.
    """
    from appell.papers.cao2024.studies import StudyResult, _run, _write_summary, success

    out = Path(out)
    if rates is None:
        rates = default_rates(grid if grid is not None else (40 if fine else 12))
    if fine and tuple(delays) == DEFAULT_DELAYS:
        delays = (0, 1, 2, 3)
    scales = tuple(float(s) for s in noise_scales)
    specs = {f"noise-{s:g}": sample_rate_spec(scenario, rates, delays, s, t_final) for s in scales}
    data = {key: _run(spec, out / key, options) for key, spec in specs.items()}
    first = next(iter(specs.values()))
    minimum = _linear_minimum(first.base, delays)
    summary: dict[str, Any] = {
        "study": "sample-rate",
        "scenario": scenario,
        "rates_hz": [float(r) for r in rates],
        "noise_scales": list(scales),
        "delays": {},
    }
    for d in delays:
        entry: dict[str, Any] = {"linear_minimum_hz": minimum.get(int(d))}
        for key, df in data.items():
            g = df[df["sampling.delay_samples"] == d].sort_values("sampling.rate_hz")
            ok = success(g).to_numpy(dtype=bool)
            r = g["sampling.rate_hz"].to_numpy(dtype=float)
            failed = np.flatnonzero(~ok)
            lowest = float(r[failed[-1] + 1]) if len(failed) and failed[-1] + 1 < len(r) else None
            if not len(failed):
                lowest = float(r[0])
            entry[key] = {
                "lowest_settled_rate_hz": lowest,
                "success": {f"{rate:g}": bool(v) for rate, v in zip(r, ok)},
                "settle_time": {f"{rate:g}": _finite(t) for rate, t in zip(r, g["settle_time"])},
            }
        summary["delays"][str(int(d))] = entry
    first_key = next(iter(data))
    lows = []
    for d, e in summary["delays"].items():
        got, linear = e[first_key]["lowest_settled_rate_hz"], e["linear_minimum_hz"]
        shown = f"{got:g} Hz" if got is not None else "none on the grid"
        lows.append(f"{d} delay: {shown}" + (f" (linear {linear:.0f} Hz)" if linear is not None else ""))
    summary["headline"] = f"lowest settled rate ({first_key}): " + "; ".join(lows)
    figures = _figure(data, delays, minimum, out / "sample_rate", first.base)
    _write_summary(out, summary)
    return StudyResult("sample-rate", out, data, figures, summary)


def _finite(value: Any) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def _linear_minimum(base: Any, delays: Sequence[int]) -> dict[int, float | None]:
    """The lowest stable rate of the linearized loop per delay (None where the analysis cannot say)."""
    from appell.analysis import minimum_sample_rate

    model = base.make_model()
    law = base.controller_for(model)
    law = getattr(law, "inner", law)  # the sampled law's inner law: the analysis adds the hold and delay
    point = base.operating_point.values()
    out: dict[int, float | None] = {}
    for d in delays:
        try:
            out[int(d)] = float(minimum_sample_rate(model, law, int(d), **point))
        except (InvalidInputError, np.linalg.LinAlgError):
            out[int(d)] = None
    return out


def _figure(
    data: dict[str, Any], delays: Sequence[int], minimum: dict[int, float | None], stem: Path, base: Any
) -> Any:
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(
        1, len(data), figsize=(6.4 * len(data), 4.6), constrained_layout=True, squeeze=False, sharey=True
    )
    colours = plt.get_cmap("tab10")
    settled = [float(t) for df in data.values() for t in df["settle_time"] if math.isfinite(float(t))]
    top = 1.15 * max(settled) if settled else 1.0  # the failures are drawn in a row above the settled runs
    for ax, (key, df) in zip(axes[0], data.items()):
        for j, d in enumerate(delays):
            g = df[df["sampling.delay_samples"] == d].sort_values("sampling.rate_hz")
            r = g["sampling.rate_hz"].to_numpy(dtype=float)
            st = g["settle_time"].to_numpy(dtype=float)
            ok = (g["status"] == "finished").to_numpy() & np.isfinite(st)
            c = colours(j)
            ax.plot(r[ok], st[ok], "o-", color=c, ms=4, label=f"{d} sample{'s' if d != 1 else ''} of delay")
            ax.plot(r[~ok], np.full(int((~ok).sum()), top * (1.0 - 0.02 * j)), "x", color=c, ms=7)
            if minimum.get(int(d)):
                ax.axvline(float(minimum[int(d)]), color=c, ls="--", lw=1.0)  # type: ignore[arg-type]
        ax.set_ylim(0.0, 1.08 * top)
        ax.set_xscale("log")
        ax.set_xlabel("sample rate [Hz]")
        ax.set_title(f"sensor noise x {key.removeprefix('noise-')}", fontsize=10)
        ax.legend(fontsize=8, loc="lower right")
    axes[0][0].set_ylabel("settling time [s]; x (top): fell, diverged or not settled")
    fig.suptitle(
        f"The law sampled ({base.model_class().name}): settling time against the sample rate\n"
        "dashed: lowest stable rate of the exact discretization of the linearized loop",
        fontsize=10,
    )
    return save_figure(fig, stem, svg=True)
