"""Gripping styles: the paper's 17, the tri-finger hand's, parsing and every refusal."""
from __future__ import annotations

import pytest

from mjx_chop.cli import main
from mjx_chop.errors import ConfigError
from mjx_chop.grip.styles import enumerate_styles, make_style, parse_style

PAPER_17 = {
    (1, 1, 1, 2, 0), (1, 1, 1, 1, 2), (1, 1, 2, 0, 0), (1, 0, 1, 2, 0), (1, 0, 0, 1, 2),
    (1, 0, 1, 0, 2), (1, 0, 1, 1, 2), (1, 0, 1, 2, 2), (1, 1, 0, 0, 2), (1, 1, 0, 1, 2),
    (1, 1, 0, 2, 0), (1, 1, 0, 2, 2), (1, 1, 1, 0, 2), (1, 1, 1, 2, 2), (1, 1, 2, 0, 2),
    (1, 1, 2, 2, 0), (1, 1, 2, 2, 2),
}


def test_five_fingers_give_the_papers_17() -> None:
    styles = enumerate_styles(5)
    assert {s.contacts for s in styles} == PAPER_17
    assert len(styles) == 17


def test_trifinger_styles() -> None:
    assert [s.contacts for s in enumerate_styles(3)] == [(1, 1, 2)]
    assert {s.contacts for s in enumerate_styles(4)} == {(1, 0, 1, 2), (1, 1, 0, 2), (1, 1, 2, 0), (1, 1, 1, 2), (1, 1, 2, 2)}
    with pytest.raises(ConfigError, match="n_fingers=2"):
        enumerate_styles(2)


@pytest.mark.parametrize("text", ["1,1,1,2,0", "11120", "(1, 1, 1, 2, 0)", "standard", " Standard "])
def test_parse_forms(text: str) -> None:
    s = parse_style(text)
    assert s.contacts == (1, 1, 1, 2, 0) and s.name == "standard" and s.key == "11120"
    assert s.fingers_on(1) == (0, 1, 2) and s.fingers_on(2) == (3,) and s.touching == (0, 1, 2, 3)


@pytest.mark.parametrize("name, contacts", [("forsaken-pinky", (1, 1, 1, 1, 2)), ("right-hand-rule", (1, 1, 2, 0, 0)),
                                            ("dino-claws", (1, 0, 1, 2, 0))])
def test_named_styles(name, contacts) -> None:
    assert parse_style(name).contacts == contacts


@pytest.mark.parametrize(
    "text, n, message",
    [
        ("1,1,1,2", 5, "has 4 entries; this hand has 5 fingers"),
        ("1,1,3,2,0", 5, "has entry 3; allowed entries: 0 (no contact), 1 (upper stick), 2 (lower stick)"),
        ("2,1,1,2,0", 5, "pruned: the thumb must touch the upper stick"),
        ("1,2,1,0,0", 5, "pruned: fingers cross"),
        ("1,1,1,1,0", 5, "pruned: stick 2 is touched by no finger other than the thumb"),
        ("1,0,2,2,0", 5, "pruned: stick 1 is touched by no finger other than the thumb"),
        ("octopus", 5, "cannot read style 'octopus'"),
        ("standard", 3, "defined for 5 fingers; this hand has 3"),
    ],
)
def test_refusals(text: str, n: int, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_style(text, n)
    assert message in str(e.value)


def test_make_style_checks_length_for_the_hand() -> None:
    assert make_style((1, 1, 2), 3).contacts == (1, 1, 2)
    with pytest.raises(ConfigError, match="this hand has 3 fingers"):
        make_style((1, 1, 1, 2, 0), 3)


def test_cli_styles(capsys) -> None:
    assert main(["styles"]) == 0
    out = capsys.readouterr().out
    assert "1,1,1,2,0" in out and "standard" in out and out.count("\n") >= 18
    assert main(["styles", "--hand", "trifinger", "--json"]) == 0
    import json

    rows = json.loads(capsys.readouterr().out)
    assert rows == [{"style": "1,1,2", "name": "", "stick1": ["thumb", "index"], "stick2": ["middle"]}]
    assert main(["styles", "--hand", "octopus"]) == 2
