"""The relocation grip stored as data (``control.shipped_grip``): what is written loads back bit
for bit, and a file that is not a grip of this hand is refused by name."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mjx_chop.control.shipped_grip import ShippedGrip, load_relocation_grip, save_relocation_grip
from mjx_chop.errors import ConfigError

JOINTS = ("a_flex", "b_flex", "c_pip")


def _grip(rng: np.random.Generator) -> ShippedGrip:
    return ShippedGrip("1,2,0", rng.uniform(0.02, 0.13, 3), rng.normal(0, 0.5, 3).astype(np.float32).astype(np.float64),
                       rng.normal(0, 0.05, (3, 3)), {"candidate": 7, "note": "test"})


def test_roundtrip_is_exact_and_by_joint_name(tmp_path) -> None:
    rng = np.random.default_rng(0)
    grip = _grip(rng)
    path = str(tmp_path / "g.json")
    save_relocation_grip(path, grip, "toy", JOINTS)
    back = load_relocation_grip(path, "toy", JOINTS, 3)
    assert back.style == "1,2,0" and back.record == {"candidate": 7, "note": "test"}
    for a, b in ((back.x, grip.x), (back.q_hand, grip.q_hand), (back.contact_points_palm, grip.contact_points_palm)):
        assert np.array_equal(a, b)
    # the env's joint order decides the vector's order, not the file's
    reordered = load_relocation_grip(path, "toy", JOINTS[::-1], 3)
    assert np.array_equal(reordered.q_hand, grip.q_hand[::-1])
    assert load_relocation_grip(str(tmp_path / "none.json"), "toy", JOINTS, 3) is None


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.pop("q_hand_rad"), r"missing \['q_hand_rad'\]"),
    (lambda d: d.update(hand="large"), "of the 'large' hand, not 'toy'"),
    (lambda d: d["q_hand_rad"].pop("b_flex"), r"missing \['b_flex'\]"),
    (lambda d: d["q_hand_rad"].update(extra=0.1), "4 given for 3"),
    (lambda d: d.update(x_m=[0.1, 0.1]), r"x_m has shape \(2,\)"),
    (lambda d: d["contact_points_palm_m"][0].__setitem__(1, float("nan")), "NaN or inf"),
])
def test_refuses_what_is_not_this_hands_grip(tmp_path, edit, match) -> None:
    path = str(tmp_path / "g.json")
    save_relocation_grip(path, _grip(np.random.default_rng(1)), "toy", JOINTS)
    with open(path) as f:
        data = json.load(f)
    edit(data)
    with open(path, "w") as f:
        json.dump(data, f)
    with pytest.raises(ConfigError, match=match):
        load_relocation_grip(path, "toy", JOINTS, 3)


def test_refuses_a_file_that_is_not_json(tmp_path) -> None:
    path = tmp_path / "g.json"
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="cannot be read as a relocation grip"):
        load_relocation_grip(str(path), "toy", JOINTS, 3)
