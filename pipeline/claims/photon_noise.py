"""The paper's claims of the ``photon_noise`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: The paper's orderings of noise_error, smallest first.
PAPER_ORDER = {"flat": {"high_flux": ["linear", "modulated", "gs", "gs_unwrap"],
                        "low_flux": ["linear", "gs", "modulated", "gs_unwrap"]},
               "turbulent": {"note": "the same trend, with an offset for the linear nPWFS (non-linearity)"}}


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"ordering": PAPER_ORDER, "unwrapping_moves_noise_to_low_orders": True}


def _linear_below_modulated(s):
    ne = C.get(s, "noise_error", "flat")
    flux = list(C.get(ne, "linear"))
    below = [C.get(ne, "linear", f) < C.get(ne, "modulated", f) for f in flux]
    v = C.REPRODUCED if all(below) else C.WITHIN if 2 * sum(below) > len(below) else C.NOT_REPRODUCED
    return v, f"linear < modulated at {sum(below)} of {len(below)} fluxes"


def _noise_to_low_orders(s):
    lo = C.get(s, "low_order_noise")
    g, u = C.get(lo, "gs", "fraction"), C.get(lo, "gs_unwrap", "fraction")
    v = C.at_least_twice(u, g, "low_order_noise")
    return v, (f"Noll 2–11 hold {100 * u:.0f} % of the noise with unwrapping, {100 * g:.0f} % without "
               f"({C.fmt(C.get(lo, 'photons'))} photons)")


CLAIMS = (
    C.Claim("photon_noise", "flat wavefront, high flux: noise ordering", "linear < modulated < gs < gs_unwrap",
            "✔ the same order, ≈ one adjacent swap", C.ordering("flat", "high_flux")),
    C.Claim("photon_noise", "flat wavefront, low flux: noise ordering", "linear < gs < modulated < gs_unwrap",
            "✔ the same order, ≈ one adjacent swap", C.ordering("flat", "low_flux")),
    C.Claim("photon_noise", "flat wavefront, high flux: ordering of the error against the true phase "
            "(noise and each reconstructor's noise-free bias)", "linear < modulated < gs < gs_unwrap",
            "✔ the same order, ≈ one adjacent swap", C.ordering("flat", "high_flux", "ordering_total")),
    C.Claim("photon_noise", "the linear nPWFS propagates less noise than the modulated PWFS", "at every flux",
            "✔ every flux, ≈ most", _linear_below_modulated),
    C.Claim("photon_noise", "unwrapping moves noise into the low orders", "modal plot at 8000 photons",
            "✔ Noll 2–11's share at least doubles, ≈ grows", _noise_to_low_orders),
)


__all__ = ["CLAIMS", "PAPER"]
