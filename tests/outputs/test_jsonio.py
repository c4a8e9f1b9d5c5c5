"""JSON output (outputs/jsonio.py): numpy values written as plain JSON and read back equal,
the file complete, with a final newline, and nothing left beside it."""

import json

import numpy as np
import pytest

from vs_mujoco.outputs.jsonio import json_default, write_json


def test_numpy_values_round_trip(tmp_path):
    """Arrays become nested lists and numpy scalars Python numbers, of the same values;
    the file is indented and ends in one newline; no temporary file stays."""
    obj = {"a": np.arange(6, dtype=np.int64).reshape(2, 3), "f": np.float32(0.25),
           "i": np.int16(-7), "b": np.bool_(True), "plain": [1, "x", None],
           "x": np.array([1.5, -2.0])}
    p = tmp_path / "o.json"
    write_json(p, obj)
    text = p.read_text()
    assert text.endswith("}\n") and not text.endswith("\n\n")
    assert text.startswith('{\n  "a": [\n')  # indent=2
    back = json.loads(text)
    assert back == {"a": [[0, 1, 2], [3, 4, 5]], "f": 0.25, "i": -7, "b": True,
                    "plain": [1, "x", None], "x": [1.5, -2.0]}
    assert type(back["i"]) is int and type(back["f"]) is float and type(back["b"]) is bool
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o.json"]


def test_an_existing_file_is_replaced_whole(tmp_path):
    """A second write replaces the first (a longer file shortened leaves no tail)."""
    p = tmp_path / "o.json"
    write_json(p, {"k": list(range(100))})
    write_json(p, {"k": 1})
    assert json.loads(p.read_text()) == {"k": 1}


def test_an_unknown_type_names_itself():
    """What json_default cannot convert raises TypeError naming the type, so json.dumps
    fails instead of writing something else."""
    with pytest.raises(TypeError, match="not JSON serialisable: complex"):
        json_default(1j)
    with pytest.raises(TypeError, match="set"):
        json.dumps({"s": {1, 2}}, default=json_default)
    assert json_default(np.float64(2.5)) == 2.5 and type(json_default(np.float64(2.5))) is float
