"""Store inspection and repair on a tiny store written directly (no campaign)."""

import numpy as np

from pipeline.campaign import store
from pipeline.campaign.study import Group, Variable

COORDS = {"level": np.arange(2), "screen": np.arange(4), "x": np.arange(3)}
VARIABLES = {"err": Variable(("level", "screen")), "map": Variable(("level", "x")), "total": Variable(("x",))}
#: A coordinate no study has: its meaning given with the group (pipeline.campaign.coordinates).
LEVEL = {"level": {"units": "1", "description": "a toy level"}}
LAYOUT = {"": Group(coords=COORDS, case_dims=("level", "screen"), batch_dim="screen", variables=VARIABLES,
                    coord_attrs=LEVEL)}


def _filled(tmp_path):
    path = tmp_path / "s.zarr"
    store.create(path, COORDS, VARIABLES, ("level", "screen"), "screen", 2, {"study": "t"}, LEVEL)
    dims = {k: v.dims for k, v in VARIABLES.items()}
    for lv in range(2):
        for s0 in (0, 2):
            region = {"level": slice(lv, lv + 1), "screen": slice(s0, s0 + 2)}
            values = {"err": np.full((1, 2), lv + s0 + 1.0)}
            if s0 == 0:
                values["map"] = np.full((1, 3), 10.0 + lv)
            if lv == 0 and s0 == 0:
                values["total"] = np.arange(3.0)
            store.write_region(path, region, values, dims, ("level", "screen"))
    return path


def test_a_sound_store_has_no_damage(tmp_path):
    path = _filled(tmp_path)
    assert store.inspect(path) == [] and store.inspect(path, {"": [*VARIABLES, "done"]}) == []
    assert store.done_mask(path).all()


def test_damage_is_located_and_repair_resets_exactly_its_cases(tmp_path):
    path = _filled(tmp_path)
    (path / "err" / "1.1").write_bytes(b"not a chunk")
    (path / "map" / ".zarray").unlink()
    damage = store.inspect(path, {"": [*VARIABLES, "done"]})
    assert {(d.variable, d.chunk) for d in damage} == {("err", (1, 1)), ("map", None)}
    assert "err chunk 1.1" in {str(d).split(":")[0] for d in damage}
    n = store.repair(path, damage, LAYOUT, 2)
    # err chunk (1, 1): level 1, screens 2-3; map's chunks are still on disk, so its metadata alone comes back.
    assert n == 2
    done = store.done_mask(path)
    assert not done[1, 2:].any() and done.sum() == 6
    assert store.inspect(path, {"": [*VARIABLES, "done"]}) == []
    np.testing.assert_array_equal(store.open_dataset(path)["map"].values, [[10.0] * 3, [11.0] * 3])
    assert store.read_attrs(path)["study"] == "t"


def test_lost_case_free_variable_resets_every_case(tmp_path):
    path = _filled(tmp_path)
    (path / "total" / "0").write_bytes(b"\x01" * 5)
    n = store.repair(path, store.inspect(path), LAYOUT, 2)
    assert n == 8 and not store.done_mask(path).any()


def test_partial_writes_of_a_killed_run_are_removed(tmp_path):
    path = _filled(tmp_path)
    (path / "err" / "0.a1b2.partial").write_bytes(b"half")
    assert store.remove_partial_writes(path) == 1
    assert not list(path.rglob("*.partial")) and store.inspect(path) == []
