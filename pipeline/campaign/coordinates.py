"""What every store coordinate is: its units and a description, written as the coordinate's attributes.

A coordinate name means one thing in every study; where a group's coordinate means another (the bench
calibration's ``x``, ``y`` in pixels) its :class:`~pipeline.campaign.study.Group` says so
(``coord_attrs``). Labels (strings) carry a description and no units. A coordinate named nowhere is refused
when the store is created, so no store is written with a coordinate of unknown unit.
"""

from __future__ import annotations

#: name -> (units, description); units "" for labels, "1" for counts and indices.
COORDINATES: dict[str, tuple[str, str]] = {
    "D_over_r0": ("1", "telescope diameter over Fried's parameter r0 (r0 at the screens' wavelength: "
                       "system.wavelength; broadband: study.wavelength_0)"),
    "d_over_r0": ("1", "telescope diameter over Fried's parameter r0 of the moving layer (r0 at system.wavelength)"),
    "x": ("pupil diameters", "pupil-plane position of a pixel's centre across the pupil (columns)"),
    "y": ("pupil diameters", "pupil-plane position of a pixel's centre across the pupil (rows)"),
    "fx": ("lambda/D", "focal-camera pixel position (columns), at system.wavelength"),
    "fy": ("lambda/D", "focal-camera pixel position (rows), at system.wavelength"),
    "row": ("px", "detector row"),
    "col": ("px", "detector column"),
    "screen": ("1", "index of a turbulent screen (its seed is the engine's for this case)"),
    "frame": ("1", "index of a recorded frame"),
    "iteration": ("iterations", "GS iterations run when the phase was recorded"),
    "n_iter": ("iterations", "GS iterations run"),
    "budget": ("iteration-equivalents", "a solver's budget: 4 FFTs of the model's length each"),
    "iterations_per_frame": ("iterations", "GS iterations per loop frame"),
    "amplitude": ("rad rms", "rms amplitude of the input phase over the pupil (a mode's, or a screen's scaled to it)"),
    "input_rms": ("rad rms", "rms of the input phase over the pupil"),
    "photons": ("photons per frame", "photons of a frame, the detector's total (Poisson noise)"),
    "wavelength": ("m", "a wavelength sample of the flat spectrum"),
    "mode": ("1", "Noll index of a Zernike mode"),
    "actuator": ("1", "index of a DM actuator"),
    "step": ("1", "loop step (frame) number, 0 the first"),
    "run": ("1", "index of a repeated timing run"),
    "size": ("px", "FFT length (pixels across the grid)"),
    "workers": ("1", "worker processes"),
    "threads": ("1", "threads per transform"),
    "batch": ("1", "measurements per batched call"),
    "reconstructor": ("", "the reconstructor (GS, GS + unwrapping, linear, modulated linear ...)"),
    "solver": ("", "the solver (pipeline.reconstruct.solvers.SOLVERS)"),
    "mask": ("", "the Fourier-filtering sensor's mask kind"),
    "case": ("", "the photon-noise case (a flat or a turbulent wavefront)"),
    "band": ("", "monochromatic or broadband measurement"),
    "part": ("", "the broadband study's part (Z19 linearity or convergence)"),
    "method": ("", "GS or focal-plane-assisted GS"),
    "controller": ("", "the loop's controller"),
    "dm_param": ("", "a DM registration parameter"),
    "axis": ("", "x (columns) or y (rows)"),
    "face": ("", "a pyramid face (by its tilt's direction)"),
    "backend": ("", "FFT library"),
    "dtype": ("", "the fields' precision"),
    "impl": ("", "the GS iteration's implementation"),
    "policy": ("", "the FFT backend's choice"),
    "kernels": ("", "the elementwise kernels (numba or NumPy)"),
}


def coordinate_attrs(name: str, values, override: dict | None = None) -> dict:
    """The attributes of coordinate ``name`` (``units`` unless a label, ``description``); ``override`` (a group's
    own meaning of that name) first. A ``ValueError`` names a coordinate neither knows."""
    if override and name in override:
        return dict(override[name])
    if name not in COORDINATES:
        raise ValueError(f"coordinate {name!r}: no units or description: add it to "
                         "pipeline.campaign.coordinates.COORDINATES (or to the group's coord_attrs)")
    units, description = COORDINATES[name]
    return {"units": units, "description": description} if units else {"description": description}


__all__ = ["COORDINATES", "coordinate_attrs"]
