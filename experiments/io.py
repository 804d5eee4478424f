"""Output ownership: a command writes only into a folder it created, or one that
carries its own marker from an earlier run of the same command.

    out = claim_output_dir(args.out, "study", force=args.force, resume=args.resume)
    ...validate every other argument...
    create_output_dir(out, "study")          # only now is anything created
    ...work, writing with optigeo.atomic...

A folder it owns holds the marker file `.optigeo-output.json` ({"command": ...}).
Anything else at the path (a user's non-empty folder, a regular file, another
command's output) is refused with a ValueError naming the path, before any work
and before anything (parents included) is created. An earlier output of the same
command is overwritten only with `force` (continued with `resume`), and then only
the files the command itself writes (`remove_outputs`).

Single-file outputs (`--json PATH`, `export --out M.onnx`, `worlds --xml`) go
through `claim_output_file`: an existing file is overwritten only with `force` and
only when `owned(path)` says this command wrote it (JSON files carry
`"written_by": "optigeo <command>"`, see `stamp`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable, Iterable

from optigeo.atomic import atomic_write_bytes, atomic_write_json  # noqa: F401  (re-exported)

MARKER = ".optigeo-output.json"


class OutputRefused(ValueError):
    """The output path is not this command's to write (exit 2 at the CLI)."""


def _path(path: str | os.PathLike, what: str) -> Path:
    if not str(path).strip():
        raise OutputRefused(f"{what} is empty: give a path")
    return Path(path).expanduser()


def _check_creatable(p: Path, what: str) -> None:
    """The nearest existing ancestor of `p` must be a writable folder."""
    parent = p.parent if p.parent != p else p
    while not parent.exists():
        if parent.is_symlink():  # a dangling link in the way
            raise OutputRefused(f"{what} {str(p)!r}: {str(parent)!r} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise NotADirectoryError(f"{what} {str(p)!r}: {str(parent)!r} exists and is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(f"{what} {str(p)!r}: {str(parent)!r} is not writable")


def read_marker(path: str | os.PathLike) -> str | None:
    """The command whose marker `path` carries, or None when it has none."""
    marker = Path(path) / MARKER
    if not marker.is_file():
        return None
    try:
        data = json.loads(marker.read_text())
    except (OSError, ValueError):
        data = None
    if not isinstance(data, dict) or not isinstance(data.get("command"), str):
        raise OutputRefused(f"{marker} is not an optigeo output marker; not touching {str(path)!r}")
    return data["command"]


def owned_entries(path: Path) -> list[str]:
    """Names in `path` other than the marker (what an earlier run left)."""
    return sorted(e.name for e in path.iterdir() if e.name != MARKER)


def claim_output_dir(path: str | os.PathLike, command: str, *, force: bool = False, resume: bool = False,
                     resumable: bool = False, adopt: Callable[[Path], bool] | None = None) -> Path:
    """Check that `command` may write the folder `path`; create nothing. Returns it resolved.

    Allowed: a path that does not exist (its nearest existing ancestor a writable
    folder), an empty folder, or a folder with this command's marker. A marked
    folder holding an earlier output needs `force` (overwrite) or `resume` (continue);
    `resumable` only words the refusal. `adopt(path)` may accept an unmarked folder
    that holds nothing but this command's own files (outputs from before markers).

    Raises:
        OutputRefused (a ValueError) naming the path: empty path, a regular file, a
            non-empty folder without this command's marker, another command's
            output, an earlier output without force/resume, force with resume.
        NotADirectoryError / PermissionError: the path cannot be created or written.
    """
    what = "output folder"
    p = _path(path, what)
    if force and resume:
        raise OutputRefused("--force and --resume exclude each other: --force starts over, --resume continues")
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise OutputRefused(f"{what} {str(p)!r} exists and is not a directory (it is kept; choose another path)")
        owner = read_marker(p)
        entries = owned_entries(p)
        if owner is None and entries and not (adopt is not None and adopt(p)):
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise OutputRefused(f"{what} {str(p)!r} is a non-empty folder that `optigeo {command}` did not "
                                f"create ({shown}); nothing was changed: choose a new or empty folder")
        if owner is not None and owner != command:
            raise OutputRefused(f"{what} {str(p)!r} holds the output of `optigeo {owner}`, not `optigeo {command}`; "
                                "choose another folder")
        if owner == command and entries and not (force or resume):
            hint = "--resume to continue it or --force to start over" if resumable else "--force to overwrite it"
            raise OutputRefused(f"{what} {str(p)!r} holds an earlier `optigeo {command}` output; pass {hint}")
        if not os.access(p, os.W_OK | os.X_OK):
            raise PermissionError(f"{what} {str(p)!r} is not writable")
    else:
        _check_creatable(p, what)
    return p.resolve()


def create_output_dir(path: str | os.PathLike, command: str) -> Path:
    """Create `path` (parents included) and write `command`'s marker; call after every check.

    Raises PermissionError naming the path when it cannot be created.
    """
    p = _path(path, "output folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PermissionError(f"cannot create output folder {str(p)!r}: {exc.strerror}") from None
    owner = read_marker(p)
    if owner is None:
        atomic_write_json(p / MARKER, {"command": command})
    elif owner != command:
        raise OutputRefused(f"output folder {str(p)!r} holds the output of `optigeo {owner}`")
    return p.resolve()


def remove_outputs(path: Path, patterns: Iterable[str]) -> list[str]:
    """With --force: delete the entries of a marked folder matching `patterns` (the
    command's own output names, globs allowed); everything else stays. Returns them."""
    if read_marker(path) is None:
        raise OutputRefused(f"{path} carries no optigeo marker; not removing anything")
    removed = []
    for pattern in patterns:
        for entry in sorted(path.glob(pattern)):
            if entry.name == MARKER:
                continue
            shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()
            removed.append(entry.name)
    return removed


def clean_partial(folder: Path, names: Iterable[str] | None = None) -> list[str]:
    """Remove the temporaries a killed run left in `folder`: atomic writes use siblings
    named `.<name>.<random>.tmp` (files, optigeo.atomic) and `.<name>.tmp-<random>` /
    `.<name>.old-<random>` (frame folders, optigeo.frames). `names` limits it to those
    targets (the folder may hold the user's own dot files). Returns what was removed."""
    if not folder.is_dir():
        return []
    names = None if names is None else tuple(names)
    removed = []
    for p in sorted(folder.iterdir()):
        if not (p.name.startswith(".") and (".tmp" in p.name or ".old-" in p.name)):
            continue
        if names is None or any(p.name.startswith(f".{n}.") for n in names):
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            removed.append(p.name)
    return removed


def stamp(command: str, obj: dict) -> dict:
    """`obj` with "written_by": "optigeo <command>", so a later --force knows the file is ours."""
    return {"written_by": f"optigeo {command}", **obj}


def json_written_by(command: str) -> Callable[[Path], bool]:
    """owned(path) for JSON outputs: true when the file is a JSON object stamped by `command`."""
    def owned(path: Path) -> bool:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return False
        return isinstance(data, dict) and data.get("written_by") == f"optigeo {command}"
    return owned


def claim_output_file(path: str | os.PathLike, command: str, *, flag: str, force: bool = False,
                      owned: Callable[[Path], bool] | None = None) -> Path:
    """Check that `command` may write the file `path` (given as `flag`); create nothing.

    An existing file is refused unless `force`, and even then unless `owned(path)`
    says this command wrote it (default: a JSON file stamped by `command`).

    Raises OutputRefused naming `flag` and the path, NotADirectoryError or PermissionError.
    """
    p = _path(path, flag)
    owned = owned or json_written_by(command)
    if p.is_dir():
        raise OutputRefused(f"{flag} {str(p)!r} is a folder; give a file path")
    if p.exists() or p.is_symlink():
        if not p.is_file():
            raise OutputRefused(f"{flag} {str(p)!r} exists and is not a regular file")
        if not force:
            raise OutputRefused(f"{flag} {str(p)!r} exists; pass --force to overwrite it (only a file "
                                f"`optigeo {command}` wrote is overwritten)")
        if not owned(p):
            raise OutputRefused(f"{flag} {str(p)!r} was not written by `optigeo {command}`; not overwriting it "
                                "even with --force")
        if not os.access(p.parent, os.W_OK | os.X_OK):
            raise PermissionError(f"{flag} {str(p)!r}: folder {str(p.parent)!r} is not writable")
    else:
        _check_creatable(p, flag)
    return p.resolve()


def write_output_file(path: Path, data: bytes) -> None:
    """Write a claimed single-file output atomically, creating its parent folders now."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PermissionError(f"cannot create folder {str(path.parent)!r}: {exc.strerror}") from None
    atomic_write_bytes(path, data)


def write_output_json(path: Path, command: str, obj: dict) -> None:
    """A claimed JSON output, stamped with the command that wrote it."""
    write_output_file(path, (json.dumps(stamp(command, obj), indent=2, sort_keys=True) + "\n").encode())


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Deprecated for commands (use claim_output_dir + create_output_dir): create `path`
    and check it can be written. Kept for callers not yet moved over (gen-data).

    Raises:
        PermissionError / NotADirectoryError naming the path.
    """
    path = _path(path, "output folder")
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"output path {str(path)!r} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PermissionError(f"cannot create output directory {str(path)!r}: {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(f"output directory {str(path)!r} is not writable")
    return path


def check_same_config(config_path: Path, config: dict, what: str) -> None:
    """A resumable output must be resumed with the config that began it: ValueError when
    `config_path` exists and holds another (or unreadable) config. `what` names the output."""
    if not config_path.exists():
        return
    try:
        same = json.loads(config_path.read_text()) == config
    except ValueError:
        same = False
    if not same:
        raise ValueError(f"{config_path.parent} holds {what} made with another config ({config_path}); "
                         "use another --out or the same options")
