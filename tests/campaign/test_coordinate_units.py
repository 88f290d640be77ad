"""Every coordinate of every store carries its units and a description (pipeline.campaign.coordinates): a
reader of a store needs no code to know that ``x`` is in pupil diameters or ``photons`` a frame's total."""

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from pipeline.campaign.coordinates import COORDINATES, coordinate_attrs
from pipeline.campaign.study import Variable


def test_every_coordinate_of_every_smoke_store_has_units(smoke_campaign):
    stores = sorted(smoke_campaign.root.glob("*/data.zarr"))
    assert len(stores) >= 12, stores
    for path in stores:
        tree = xr.open_datatree(str(path), engine="zarr", consolidated=False)
        for node in tree.subtree:
            for name, coord in node.to_dataset().coords.items():
                where = f"{path.parent.name}{node.path}:{name}"
                assert coord.attrs.get("description"), where
                if coord.dtype.kind in "iuf":
                    assert coord.attrs.get("units"), where
                else:
                    assert "units" not in coord.attrs, where


def test_the_bench_calibrations_x_is_in_pixels_and_the_phases_x_in_diameters(smoke_campaign):
    tree = xr.open_datatree(str(smoke_campaign.root / "bench_replay" / "data.zarr"), engine="zarr",
                            consolidated=False)
    assert tree["calibration"].to_dataset().x.attrs["units"] == "px"
    phases = [n for n in tree.subtree if "frame" in n.to_dataset().coords]
    assert phases and all(n.to_dataset().x.attrs["units"] == "pupil diameters" for n in phases)


def test_a_coordinate_of_unknown_unit_is_refused_and_nothing_is_written(tmp_path):
    path = tmp_path / "data.zarr"
    with pytest.raises(ValueError, match="coordinate 'weird': no units") as exc:
        store.create(path, {"weird": np.arange(3)}, {"v": Variable(("weird",), units="1", description="v")},
                     ("weird",), "weird", 1, {})
    assert "\n" not in str(exc.value) and not path.exists()


def test_a_groups_own_meaning_comes_first():
    assert coordinate_attrs("x", [0.0], {"x": {"units": "px", "description": "d"}})["units"] == "px"
    assert coordinate_attrs("x", [0.0])["units"] == COORDINATES["x"][0]
    assert "units" not in coordinate_attrs("solver", ["gs"])
