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

from pipeline.control.controllers import LinearController, SolverController
from pipeline.fft import to_host
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import restricted_product
from pipeline.reconstruct.unwrap import no_solve_unwrapping, pupil_links, pupil_regions, unwrap_phase


class DeviceGSFrame:
    """A GS :class:`SolverController`'s frame with GS, the wrap check and the projection on ``gs``'s array module.

    Parameters
    ----------
    controller : SolverController
        The host controller over the ``gs`` solver (its projector, its pupil); its unwrapping must be
        ``wls_fast`` (the one whose shortcut is what the device does).
    gs : GerchbergSaxton
        The same model's GS on the device (``backend="cupy"``), or the controller's own (NumPy: the check).
    """

    def __init__(self, controller: SolverController, gs: GerchbergSaxton | None = None):
        solver = controller.solver
        if solver.name != "gs":
            raise ValueError(f"controller.solver: the device frame runs GS, got {solver.name!r}")
        if solver.unwrap_method != "wls_fast":
            raise ValueError(f"controller.unwrap: the device frame does wls_fast's shortcut, got "
                             f"{solver.unwrap_method!r}")
        self.controller = controller
        self.gs = solver.gs if gs is None else gs
        xp = self.xp = self.gs.xp
        self._pupil = solver.model.pupil
        self._links = tuple(xp.asarray(v) for v in pupil_links(self._pupil))
        self._one_region = pupil_regions(self._pupil) == 1
        self._project = controller.projector.on(xp)
        self.host_unwraps = 0   # frames whose unwrapping went back to the host

    def _unwrapped(self, wrapped: np.ndarray):
        """The unwrapped phase, flat, on the device (piston left: the projection removes it)."""
        xp = self.xp
        if self._one_region:
            p = no_solve_unwrapping(xp.asarray(wrapped, dtype=np.float64).ravel(), *self._links, xp=xp)
            if p is not None:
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
        ref = lin.reference.ravel() / lin.reference.sum()
        self._pixels = None if lin.pixels is None else xp.asarray(lin.pixels)
        self._matrix = xp.asarray(lin.command_matrix)
        self._reference = xp.asarray(ref if lin.pixels is None else ref[lin.pixels])

    def frame(self, image: np.ndarray, n: int = 0) -> np.ndarray:
        """Commands (n_commands,) on the host of one detector frame."""
        xp = self.xp
        return to_host(restricted_product(xp.asarray(image), self._pixels, self._reference, self._matrix, xp), xp)


__all__ = ["DeviceGSFrame", "DeviceLinearFrame"]
