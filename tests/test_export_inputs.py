"""What ``cobev export commonroad`` reads: the scenario file's minimal schema and its errors
(file, entry, field), a window spec on a data root, and the missing-extra error. None of these
needs the CommonRoad packages."""

from __future__ import annotations

import json

import pytest

from cobev.data.errors import DataError
from cobev.export.windows import WindowSpec, make_window, read_scenario_list


def _write(tmp_path, data, name="set.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_minimal_schema_and_the_evaluate_set_fields(tmp_path):
    path = _write(tmp_path, {"seed": 3, "scenarios": [
        {"scene": "S", "recording": "000", "frame0": 40, "ego": 12},
        {"scene": "S", "recording": "000+aug-parallel", "frame0": 50, "ego_id": "P3",
         "kind": "twin-parallel", "supporters": ["7", "9"]},
        {"scene": "S", "recording": "001", "frame0": 60, "ego": "4", "kind": "natural",
         "twin": {"family": "crossing", "base_seed": 5, "seed": 123}},
        {"scene": "S", "recording": "001", "frame0": 70, "ego": "4", "twin": True},
    ]})
    a, b, c, d = read_scenario_list(path)
    assert a == WindowSpec("S", "000", 40, "12", "", 3, None, None, f"{path} scenarios[0]")
    assert (b.recording, b.ego_id, b.family, b.seed, b.supporters) == \
        ("000", "P3", "parallel", 3, ("7", "9"))
    assert (c.family, c.seed, c.twin_seed) == ("crossing", 5, 123)
    assert d.family == "crossing"
    assert read_scenario_list(_write(tmp_path, [{"scene": "S", "recording": "0", "frame0": 1,
                                                 "ego": "1"}], "list.json"))[0].seed == 0


@pytest.mark.parametrize("data, where, column", [
    ("{not json", "line 1", None),
    ({"scenarios": []}, "holds no scenarios", "scenarios"),
    ([5], "scenarios[0] is not an object", "scenarios"),
    ([{"recording": "0", "frame0": 1, "ego": "1"}], "scenarios[0] has no 'scene'", "scene"),
    ([{"scene": "S", "recording": "0", "frame0": "1", "ego": "1"}], "scenarios[0].frame0",
     "frame0"),
    ([{"scene": "S", "recording": "0", "frame0": 1, "ego": "../x"}], "scenarios[0].ego",
     "ego"),
    ([{"scene": "S", "recording": "0", "frame0": 1, "ego": "1", "twin": "sideways"}],
     "unknown twin family 'sideways'", "twin.family"),
    ([{"scene": "S", "recording": "0", "frame0": 1, "ego": "1", "twin": {"family": "crossing",
                                                                          "seed": "x"}}],
     "scenarios[0].twin.seed", "twin.seed"),
    ([{"scene": "S", "recording": "0", "frame0": 1, "ego": "1", "supporters": "7"}],
     "scenarios[0].supporters", "supporters"),
    ({"seed": 1.5, "scenarios": [{"scene": "S"}]}, "seed = 1.5", "seed"),
])
def test_bad_files_name_the_file_entry_and_field(tmp_path, data, where, column):
    path = _write(tmp_path, data)
    with pytest.raises(DataError) as exc:
        read_scenario_list(path)
    assert str(path) in str(exc.value) and where in str(exc.value)
    assert exc.value.column == column


def test_window_specs_on_the_builtin_root():
    from cobev.data.root import DataRoot, default_data_root

    root = DataRoot(default_data_root())
    w = make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "11"))
    assert (w.kind, w.scenario.ego_id, w.augmentation) == ("natural", "11", None)
    given = make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "11",
                                         supporters=w.scenario.comm_ids[:1]))
    assert given.scenario.comm_ids == w.scenario.comm_ids[:1]
    with pytest.raises(ValueError, match="supporter '11' is not a vehicle"):
        make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "11", supporters=("11",),
                                     where="F scenarios[2]"))
    with pytest.raises(ValueError, match=r"F scenarios\[2\]: track id .nobody. is not in"):
        make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "nobody",
                                     where="F scenarios[2]"))
    with pytest.raises(ValueError, match=r"F scenarios\[0\]: .*unknown recording '7'"):
        make_window(root, WindowSpec("SYN_Roundabout", "7", 130, "11", where="F scenarios[0]"))
    twin = make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "11", "crossing"))
    assert twin.kind == "twin-crossing" and twin.augmentation is not None
    assert twin.augmentation.pedestrian_id in set(twin.recording.track_ids.tolist())
    with pytest.raises(ValueError, match="the file records 1"):
        make_window(root, WindowSpec("SYN_Roundabout", "000", 130, "11", "crossing",
                                     twin_seed=1))


def test_without_the_extra_export_says_how_to_install(tmp_path, capsys, monkeypatch):
    from cobev.cli.main import main
    from cobev.export import extras

    monkeypatch.setitem(extras.MODULES, "commonroad", ("cobev_no_such_module_for_test",))
    out = tmp_path / "x"
    assert main(["export", "commonroad", "--scene", "SYN_Roundabout", "--frame0", "130",
                 "--ego", "11", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "needs the optional [commonroad] extra" in err and 'pip install -e ".[commonroad]"' in err
    assert not out.exists()
