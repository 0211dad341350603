"""Chopstick gripping styles (paper §5.2, SPEC §3).

A style for an N-finger hand is an N-tuple c with c_i ∈ {0, 1, 2}: the stick that finger i
(thumb first) touches, 0 for none. The pruning rules keep a style only if
  1. the thumb supports the upper stick: c_1 = 1;
  2. no fingers cross: among fingers 2..N, the non-zero entries never go from 2 back to 1;
  3. each stick is touched by at least one finger other than the thumb.
For five fingers this leaves exactly the paper's 17 styles.
"""
from __future__ import annotations

import dataclasses
import itertools
import re

from mjx_chop.errors import ConfigError

# Named styles of the five-finger hand (paper Fig. pose_name; names after macro2021).
STYLE_NAMES: dict[str, tuple[int, ...]] = {
    "standard": (1, 1, 1, 2, 0),
    "forsaken-pinky": (1, 1, 1, 1, 2),
    "right-hand-rule": (1, 1, 2, 0, 0),
    "dino-claws": (1, 0, 1, 2, 0),
}


@dataclasses.dataclass(frozen=True)
class Style:
    """A validated gripping style. ``contacts[i]`` ∈ {0, 1, 2} for finger i (thumb = 0)."""

    contacts: tuple[int, ...]

    @property
    def n_fingers(self) -> int:
        return len(self.contacts)

    @property
    def name(self) -> str:
        """The registered name, or '' for an unnamed style."""
        for name, c in STYLE_NAMES.items():
            if c == self.contacts:
                return name
        return ""

    @property
    def key(self) -> str:
        """Compact form used in file names, e.g. '11120'."""
        return "".join(map(str, self.contacts))

    def fingers_on(self, stick: int) -> tuple[int, ...]:
        """0-based indices of the fingers touching ``stick`` (1 = upper, 2 = lower)."""
        return tuple(i for i, c in enumerate(self.contacts) if c == stick)

    @property
    def touching(self) -> tuple[int, ...]:
        """0-based indices of all touching fingers (one decision variable x_i each)."""
        return tuple(i for i, c in enumerate(self.contacts) if c != 0)

    def __str__(self) -> str:
        return ",".join(map(str, self.contacts))


def pruning_violation(contacts: tuple[int, ...]) -> str | None:
    """The first pruning rule that ``contacts`` breaks, as a sentence, or None if it is valid."""
    if contacts[0] != 1:
        return "the thumb must touch the upper stick (c_1 = 1)"
    rest = [c for c in contacts[1:] if c != 0]
    for a, b in zip(rest, rest[1:]):
        if a == 2 and b == 1:
            return "fingers cross (a finger on stick 2 comes before a finger on stick 1)"
    for stick in (1, 2):
        if stick not in contacts[1:]:
            return f"stick {stick} is touched by no finger other than the thumb"
    return None


def make_style(contacts: tuple[int, ...] | list[int], n_fingers: int = 5) -> Style:
    """Validate a contact tuple for an ``n_fingers`` hand; the error names the broken rule."""
    contacts = tuple(int(c) for c in contacts)
    text = ",".join(map(str, contacts))
    if len(contacts) != n_fingers:
        raise ConfigError(f"style ({text}) has {len(contacts)} entries; this hand has {n_fingers} fingers, "
                          f"so a style needs {n_fingers} entries, each 0, 1 or 2")
    bad = [c for c in contacts if c not in (0, 1, 2)]
    if bad:
        raise ConfigError(f"style ({text}) has entry {bad[0]}; allowed entries: 0 (no contact), 1 (upper stick), "
                          "2 (lower stick)")
    why = pruning_violation(contacts)
    if why:
        raise ConfigError(f"style ({text}) is pruned: {why}")
    return Style(contacts)


def parse_style(text: str, n_fingers: int = 5) -> Style:
    """Parse '1,1,1,2,0', '11120', '(1, 1, 1, 2, 0)' or a registered name."""
    t = text.strip().lower()
    if t in STYLE_NAMES:
        contacts = STYLE_NAMES[t]
        if len(contacts) != n_fingers:
            raise ConfigError(f"style {text!r} is defined for {len(contacts)} fingers; this hand has {n_fingers}")
        return make_style(contacts, n_fingers)
    digits = re.sub(r"[\s,()\[\]]", "", t)
    if not digits or not digits.isdigit():
        raise ConfigError(f"cannot read style {text!r}: give {n_fingers} digits from 0-2 "
                          f"('1,1,1,2,0' or '11120') or a name: {', '.join(STYLE_NAMES)}")
    return make_style(tuple(int(ch) for ch in digits), n_fingers)


def enumerate_styles(n_fingers: int = 5) -> list[Style]:
    """All valid styles of an ``n_fingers`` hand, in lexicographic order of their tuples."""
    if n_fingers < 3:
        raise ConfigError(f"n_fingers={n_fingers}: a valid style needs a thumb and a finger on each stick (≥ 3)")
    out = []
    for rest in itertools.product((0, 1, 2), repeat=n_fingers - 1):
        contacts = (1, *rest)
        if pruning_violation(contacts) is None:
            out.append(Style(contacts))
    return out


def style_table(n_fingers: int, finger_names: tuple[str, ...]) -> list[dict]:
    """Rows for ``mjx-chop styles``: tuple, name, fingers on stick 1 and on stick 2."""
    return [
        {
            "style": str(s),
            "name": s.name,
            "stick1": [finger_names[i] for i in s.fingers_on(1)],
            "stick2": [finger_names[i] for i in s.fingers_on(2)],
        }
        for s in enumerate_styles(n_fingers)
    ]
