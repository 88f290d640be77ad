"""The ``photon_noise`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.photon_noise import PAPER


def _order(values: dict) -> list:
    return [k for k, _ in sorted(values.items(), key=lambda kv: kv[1])]


def summary(ds) -> dict:
    ph = ds["photons"].values
    hi, lo = ph.max(), ph.min()
    out = {"noise_error": {}, "ordering": {}, "bias_error": {}, "total_error": {}, "ordering_total": {},
           "crb": {}, "noise_over_crb": {}}
    for case in ds["case"].values:
        ne = ds["noise_error"].sel(case=case)
        out["crb"][str(case)] = {f"{p:g}": float(f"{float(ds['crb'].sel(case=case, photons=p).sum()):.4g}")
                                 for p in ph}
        out["noise_over_crb"][str(case)] = {
            str(r): {f"{p:g}": round(float(ds["noise_over_crb"].sel(case=case, reconstructor=r, photons=p)), 3)
                     for p in ph} for r in ds["reconstructor"].values}
        out["noise_error"][str(case)] = {str(r): {f"{p:g}": round(float(ne.sel(reconstructor=r, photons=p)), 5)
                                                  for p in ph} for r in ds["reconstructor"].values}
        at = {f: {str(r): float(ne.sel(reconstructor=r, photons=p)) for r in ds["reconstructor"].values}
              for f, p in (("high_flux", hi), ("low_flux", lo))}
        out["ordering"][str(case)] = {f: _order(v) for f, v in at.items()}
        out["bias_error"][str(case)] = {str(r): round(float(ds["bias_error"].sel(case=case, reconstructor=r)), 5)
                                        for r in ds["reconstructor"].values}
        # Error against the truth rather than against the noise-free estimate: the noise and the
        # reconstructor's own (noise-free) bias in quadrature.
        total = np.sqrt(ne**2 + ds["bias_error"].sel(case=case) ** 2)
        out["total_error"][str(case)] = {str(r): {f"{p:g}": round(float(total.sel(reconstructor=r, photons=p)), 5)
                                                  for p in ph} for r in ds["reconstructor"].values}
        out["ordering_total"][str(case)] = {
            f: _order({str(r): float(total.sel(reconstructor=r, photons=p)) for r in ds["reconstructor"].values})
            for f, p in (("high_flux", hi), ("low_flux", lo))}
    out["flux"] = {"high_flux": float(hi), "low_flux": float(lo)}
    # Noise in Noll 2-11 at the flux nearest the paper's modal plot (8000 photons), flat wavefront.
    p8 = ph[np.argmin(np.abs(np.log(ph / 8000.0)))]
    var = ds["noise_variance"].sel(case="flat", photons=p8)
    low = ds["mode"].values <= 11
    out["low_order_noise"] = {"photons": float(p8), "noll": "2-11", **{
        str(r): {"rad2": round(float(var.sel(reconstructor=r).values[low].sum()), 5),
                 "fraction": round(float(var.sel(reconstructor=r).values[low].sum()
                                         / max(var.sel(reconstructor=r).values.sum(), 1e-300)), 4)}
        for r in ("gs", "gs_unwrap") if r in ds["reconstructor"].values}}
    out["definitions"] = {"ordering": "reconstructors by noise_error, smallest first",
                          "noise_error": "sqrt(sum over modes of the coefficient variance over noise draws), rad",
                          "total_error": "sqrt(noise_error^2 + bias_error^2): the error against the true phase, rad",
                          "ordering_total": "reconstructors by total_error, smallest first",
                          "crb": "Cramér–Rao bound summed over the modes, rad^2, per flux: the least modal noise "
                                 "variance an unbiased reconstructor reaches (the simulator's Fisher information)",
                          "noise_over_crb": "summed modal noise variance over crb (below 1 only for a biased "
                                            "reconstructor; the modulated PWFS's against the nPWFS's bound)",
                          "low_order_noise": "flat wavefront, flux nearest 8000 photons: noise variance summed over "
                                             "Noll 2-11 (rad^2) and its fraction of the total"}
    out["paper"] = PAPER
    return out
