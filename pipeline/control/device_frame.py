"""A controller's whole frame on its GS's array module: on a GPU with CuPy, checked on the host with NumPy.

A GS frame: GS's iterations (on the device; the wrapped phase comes back to
the host, 4 bytes a pupil pixel), then on the device the unwrapping's wrap
check -- a frame whose links all stay within (-pi, pi], as is, or recentred
on its circular mean, is its own unwrapping (``wls_fast``'s shortcut) -- and the
projection's sparse product and Gram solve; a frame with a wrapped link, or a
pupil in several regions, is unwrapped on the host by ``wls_fast``'s direct
solve (a sparse LU has no counterpart here). The linear controller's frame is
its command matrix's product on the device, float32.
"""

from __future__ import annotations

import numpy as np

from pipeline.control.controllers import GSController, LinearController
from pipeline.fft import to_host
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.unwrap import pupil_links, pupil_regions, unwrap_phase


class DeviceGSFrame:
    """A :class:`GSController`'s frame with GS, the wrap check and the projection on ``gs``'s array module.

    Parameters
    ----------
    controller : GSController
        The host controller (its projector, its pupil); its ``unwrap`` must be ``wls_fast`` (the one whose
        shortcut is what the device does).
    gs : GerchbergSaxton
        The same model's GS on the device (``backend="cupy"``), or the controller's own (NumPy: the check).
    """

    def __init__(self, controller: GSController, gs: GerchbergSaxton | None = None):
        if controller.unwrap != "wls_fast":
            raise ValueError(f"controller.unwrap: the device frame does wls_fast's shortcut, got {controller.unwrap!r}")
        self.controller = controller
        self.gs = controller.gs if gs is None else gs
        xp = self.xp = self.gs.xp
        pupil = controller.gs.model.pupil
        self._pupil = pupil
        self._i, self._j = (xp.asarray(v) for v in pupil_links(pupil))
        self._inside = xp.asarray(np.flatnonzero(pupil.ravel() > 0))
        self._weights = xp.asarray(pupil.ravel()[pupil.ravel() > 0].astype(np.float64))
        self._one_region = pupil_regions(pupil) == 1
        self._project = controller.projector.on(xp)
        self.host_unwraps = 0   # frames whose unwrapping went back to the host

    def _no_cliff(self, p) -> bool:
        return not bool(self.xp.any(self.xp.abs(p[self._j] - p[self._i]) > np.pi))

    def _unwrapped(self, wrapped: np.ndarray):
        """The unwrapped phase, flat, on the device (piston left: the projection removes it)."""
        xp = self.xp
        if self._one_region:
            p = xp.asarray(wrapped, dtype=np.float64).ravel()
            if self._no_cliff(p):
                return p
            q = p[self._inside]
            c = xp.arctan2(self._weights @ xp.sin(q), self._weights @ xp.cos(q))
            p = xp.angle(xp.exp(1j * (p - c)))
            if self._no_cliff(p):
                return p
        self.host_unwraps += 1
        return xp.asarray(unwrap_phase(wrapped, self._pupil, "wls_fast")).ravel()

    def frame(self, image: np.ndarray, n: int, start: np.ndarray | None = None) -> np.ndarray:
        """Commands (n_commands,) on the host of one frame at ``n`` GS iterations from ``start``."""
        wrapped = self.gs.reconstruct(image, n_iter=int(n), start=start)
        return to_host(self._project(self._unwrapped(wrapped)), self.xp)


class DeviceLinearFrame:
    """A :class:`LinearController`'s frame on the array module ``xp``: its command matrix's product there."""

    def __init__(self, controller: LinearController, xp=np):
        lin = controller.reconstructor
        self.xp = xp
        self._pixels = None if lin.pixels is None else xp.asarray(lin.pixels)
        self._matrix = xp.asarray(lin.command_matrix)
        ref = lin.reference.ravel() / lin.reference.sum()
        self._reference = xp.asarray(ref if lin.pixels is None else ref[lin.pixels])

    def frame(self, image: np.ndarray, n: int = 0) -> np.ndarray:
        """Commands (n_commands,) on the host of one detector frame."""
        xp = self.xp
        flat = xp.asarray(image, dtype=np.float64).ravel()
        s = (flat if self._pixels is None else flat[self._pixels]) / flat.sum() - self._reference
        return to_host(self._matrix @ s.astype(self._matrix.dtype), xp)


__all__ = ["DeviceGSFrame", "DeviceLinearFrame"]
