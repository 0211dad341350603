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


def _first_cpu_fields() -> dict[str, str]:
    """The first processor's ``/proc/cpuinfo`` fields ({} where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            block = f.read().split("\n\n")[0]
    except OSError:
        return {}
    return {k.strip(): v.strip() for k, v in (line.split(":", 1) for line in block.splitlines() if ":" in line)}


def cpu_model() -> str:
    """The host CPU's model name (``/proc/cpuinfo``; else ``platform.processor()``): the 2-core VMs
    this project runs on change between sessions, and their speeds differ by up to 2×."""
    import platform

    return _first_cpu_fields().get("model name") or platform.processor() or platform.machine()


def cpu_family() -> str | None:
    """The host CPU's vendor and family as /proc/cpuinfo gives them ("AuthenticAMD family 26"),
    None where it cannot be read: XLA's float32 rounding, and with it the grip IK's pose, follows it."""
    fields = _first_cpu_fields()
    return f"{fields.get('vendor_id', '?')} family {fields.get('cpu family', '?')}" if fields else None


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


REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def file_digest(path: str) -> str:
    """The first 16 hex digits of a file's SHA-256."""
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def package_digests() -> dict[str, str]:
    """``file_digest`` of every file of the package (sources and data; no caches), by path
    relative to the repository root ("mjx_chop/sim/env.py")."""
    package = os.path.join(REPO_ROOT, "mjx_chop")
    out = {}
    for folder, dirs, files in os.walk(package):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if not name.endswith((".pyc", ".tmp")):
                path = os.path.join(folder, name)
                out[os.path.relpath(path, REPO_ROOT)] = file_digest(path)
    return out


# Read once, when the package is first imported: the code a process runs is the code it loaded
# then, and a long run that asked git at its end (or after minutes of setup) recorded the commit
# of whatever had been committed meanwhile.
CODE_AT_IMPORT = _code_state()
DIGESTS_AT_IMPORT = package_digests()


def code_used() -> dict[str, str]:
    """The package files this process ran, as they were when it imported the package: every
    loaded ``mjx_chop`` module's source, the data files of every subpackage one of them belongs
    to (``scene/data/…`` once ``mjx_chop.scene`` is loaded), and the ``__main__`` script when it
    lies in the repository (an ``experiments/`` script; hashed now)."""
    import sys

    used = {}
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None) or ""
        rel = os.path.relpath(os.path.abspath(path), REPO_ROOT) if path else ""
        if name == "__main__" and path.endswith(".py") and not rel.startswith(".."):
            used[rel] = file_digest(path)
        elif (name == "mjx_chop" or name.startswith("mjx_chop.")) and rel in DIGESTS_AT_IMPORT:
            used[rel] = DIGESTS_AT_IMPORT[rel]
    folders = {os.path.dirname(rel) for rel in used} - {"mjx_chop", ""}
    for rel, digest in DIGESTS_AT_IMPORT.items():
        if not rel.endswith(".py") and any(rel.startswith(folder + os.sep) for folder in folders):
            used[rel] = digest
    return dict(sorted(used.items()))


def changed_code(record: dict[str, Any]) -> list[str] | None:
    """Of the files a result's ``provenance`` record says its code used (``code_files``), those
    that differ today (changed or gone), sorted; None when the record has no such list (written
    before it existed)."""
    files = record.get("code_files")
    if files is None:
        return None
    changed = []
    for rel, digest in files.items():
        path = os.path.join(REPO_ROOT, rel)
        if not os.path.isfile(path) or file_digest(path) != digest:
            changed.append(rel)
    return sorted(changed)


def provenance(command: str = "", config: Any = None) -> dict[str, Any]:
    """Where a result came from: git commit (and whether the tree had uncommitted changes) of the
    code this process imported (``CODE_AT_IMPORT``), the digests of the package files it ran
    (``code_used``: what ``changed_code`` compares), the command, the config, package versions,
    the device, the CPU model and the time (UTC)."""
    import datetime
    import platform
    import sys

    import jax
    import mujoco

    return {
        **CODE_AT_IMPORT,
        "code_files": code_used(),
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
