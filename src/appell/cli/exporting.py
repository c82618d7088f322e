"""``appell export c``: a scenario's controller as C99 for the board (see docs/export.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from appell.cli._shared import _check_out_folder, app, console

__all__ = ["export_app"]

export_app = typer.Typer(
    help="Export a scenario's controller as code for the board (appell export c SCENARIO --out DIR).",
    no_args_is_help=True,
)
app.add_typer(export_app, name="export")


@export_app.command("c")
def export_c_command(
    scenario: Annotated[str, typer.Argument(help="Scenario TOML file or shipped name (table3-set2)")],
    out: Annotated[Path, typer.Option(help="Output folder (appell_controller.h, appell_controller.c)")] = Path(
        "appell_c"
    ),
) -> None:
    """Write the scenario's controller as C99: appell_controller.h and appell_controller.c.

    No dynamic allocation, no global mutable state, only math.h and stdint.h; the header
    documents the order and units of y and u, the sample rate, the limits and the parameters
    baked in. With [sensors] and [estimator] (table3-set2-ekf) y is the sensors' readings and the
    EKF runs before the law. appell.export.load_c(DIR) runs the files back in the loop.
    """
    from appell.export import export_c
    from appell.export.nmpc import ExportedIntervals
    from appell.scenario import load_scenario

    _check_out_folder(out)
    sc = load_scenario(scenario)
    model, x0, controller = sc.build()
    # with [estimator] the filter's initial estimate is the scenario's initial state
    done = export_c(model, controller, out=out, origin=f"scenario {sc.output.name}", x0=x0)
    if isinstance(done, ExportedIntervals):  # an NMPC: its interval functions (its QP solve stays on the host)
        console.print(
            f"[green]exported:[/green] {done.header} and {done.source} — the interval functions of "
            f"{done.description} (x[{len(done.states)}]: {', '.join(done.states)}); the QP solve is not exported",
            highlight=False,
            soft_wrap=True,
        )
        console.print(f"compile: gcc -std=c99 -O2 -c {done.source}", highlight=False, soft_wrap=True)
        return
    console.print(
        f"[green]exported:[/green] {done.header} and {done.source} — {done.description}; "
        f"y[{done.n_y}] -> u[{done.n_u}]",
        highlight=False,
        soft_wrap=True,  # paths whole, whatever the terminal's width
    )
    console.print(f"compile: gcc -std=c99 -O2 -c {done.source}", highlight=False, soft_wrap=True)
