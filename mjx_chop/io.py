"""Atomic file writes: every artifact and checkpoint is written to ``path.tmp`` and renamed, so an
interrupted run never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
from typing import Any


def atomic_write_bytes(path: str, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically (tmp file + rename); creates the folder."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
    return path


def atomic_write_text(path: str, text: str) -> str:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(record: Any, path: str) -> str:
    """Atomic JSON write, indented."""
    return atomic_write_text(path, json.dumps(record, indent=2))


def write_log_table(lines: list[str], path: str, origin: dict[str, Any]) -> str:
    """Atomic text write of a command's printed table ``lines``, closed by the command and commit
    of its ``provenance`` record ``origin`` (the table's JSON twin carries the whole record)."""
    dirty = "+dirty" if origin["git_dirty"] else ""
    footer = f"(written by `{origin['command']}` at {origin['commit'][:7]}{dirty})"
    return atomic_write_text(path, "\n".join([*lines, footer, ""]))


def cpu_model() -> str:
    """The host CPU's model name (``/proc/cpuinfo``; else ``platform.processor()``): the 2-core VMs
    this project runs on change between sessions, and their speeds differ by up to 2×."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _code_state() -> dict[str, Any]:
    """The checkout's git commit and whether tracked files other than results had uncommitted
    changes (a chain of benches rewrites experiments/results/ as it goes; that is not a change to
    the code that ran); "" / False outside a git checkout."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"commit": git("rev-parse", "HEAD"),
            "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!experiments/results"))}


# Read once, when the package is first imported: the code a process runs is the code it loaded
# then, and a long run that asked git at its end (or after minutes of setup) recorded the commit
# of whatever had been committed meanwhile.
CODE_AT_IMPORT = _code_state()


def provenance(command: str = "", config: Any = None) -> dict[str, Any]:
    """Where a result came from: git commit (and whether the tree had uncommitted changes) of the
    code this process imported (``CODE_AT_IMPORT``), the command, the config, package versions,
    the device, the CPU model and the time (UTC)."""
    import datetime
    import platform
    import sys

    import jax
    import mujoco

    return {
        **CODE_AT_IMPORT,
        "command": command or " ".join(sys.argv),
        "config": config,
        "versions": {"python": platform.python_version(), "mujoco": mujoco.__version__, "jax": jax.__version__},
        "device": jax.devices()[0].device_kind,
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def save_figure(fig: Any, path: str, dpi: int = 110) -> str:
    """A matplotlib figure as PNG, written atomically; the figure is closed."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def save_image(path: str, image: Any) -> str:
    """An (H, W, 3) uint8 image as PNG, written atomically."""
    import io

    import imageio.v2 as imageio

    buf = io.BytesIO()
    imageio.imwrite(buf, image, format="png")
    return atomic_write_bytes(path, buf.getvalue())


def save_gif(path: str, frames: Any, frame_s: float) -> str:
    """Frames (each (H, W, 3) uint8) as a looping GIF, ``frame_s`` seconds each, written atomically."""
    import io

    import imageio.v2 as imageio

    buf = io.BytesIO()
    imageio.mimsave(buf, list(frames), format="GIF", duration=frame_s, loop=0)
    return atomic_write_bytes(path, buf.getvalue())
