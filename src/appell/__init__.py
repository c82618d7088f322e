"""appell: nonholonomic vehicles with the Gibbs–Appell method.

Derive (``appell.mechanics.AppellMethod``), analyse (``appell.analysis``), control
(``appell.control``) and simulate (``appell.simulate``) the autonomous unicycle of
Cao, Bui, Takács & Orosz and other rolling systems.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
