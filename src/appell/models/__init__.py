"""Published models derived with the Gibbs–Appell engine."""

from __future__ import annotations

__all__ = ["RollingDisc", "Unicycle", "WhippleBicycle"]


def __getattr__(name: str):
    if name == "Unicycle":
        from appell.models.unicycle import Unicycle

        return Unicycle
    if name == "RollingDisc":
        from appell.models.rolling_disc import RollingDisc

        return RollingDisc
    if name == "WhippleBicycle":
        from appell.models.bicycle import WhippleBicycle

        return WhippleBicycle
    raise AttributeError(name)
