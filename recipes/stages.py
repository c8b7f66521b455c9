"""When a recipe may reuse a stage of its work folder: a fingerprint of what the stage was made from.

The Franka and Hopper recipes keep every stage's result under a fixed name in their work folder (the raw
demos, each curation, each training run, each evaluation), so that a run cut short resumes where it
stopped. Reusing a result because its name exists is wrong once an input changed: after a change of the
default curation, the trainings and evaluations of the old curation would be reported as the new
default's. So each stage writes, next to its result, a record of its inputs (``<result>.stage.json``)
and is reused only while those inputs are the same; otherwise the result is deleted and made again, and
the log says which input changed.

The inputs chain through content, not through code versions: a training's inputs hold the digest of the
bytes of the dataset it read, so a change of pacer_curate that curates the same bytes keeps the trainings
that used them, and one that changes a single label retrains every row that reads it. The library's own
source (pacer_curate for a curation, policies/ for a training) is part of each stage's inputs, as is the
recipe's evaluator for an evaluation.
"""

from __future__ import annotations

import fnmatch
import functools
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DATASET_VOLATILE = ("README.md", "meta/pacer/curation.json")
"""Files of a LeRobot dataset that change from run to run without changing the data: the dataset card and
the curation's run record (its creation time and timings). Training reads neither."""
CHECKPOINT_FILES = ("*.safetensors", "config.json", "policy_*.json")
"""The files of a ``pretrained_model`` folder that an evaluation loads (``train_config.json`` holds paths
and is left out)."""


def tree_digest(root: Path, *, exclude: Iterable[str] = (), include: Iterable[str] = ("*",)) -> str:
    """SHA-256 over the relative paths and bytes of the files under ``root`` (sorted; glob filters)."""
    exclude, include = tuple(exclude), tuple(include)
    h = hashlib.sha256()
    files = sorted(p for p in Path(root).rglob("*") if p.is_file())
    for path in files:
        rel = path.relative_to(root).as_posix()
        if any(fnmatch.fnmatch(rel, pat) for pat in exclude):
            continue
        if not any(fnmatch.fnmatch(path.name, pat) for pat in include):
            continue
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def dataset_digest(root: Path) -> str:
    """The digest of a LeRobot dataset's data and metadata (what a training reads)."""
    return tree_digest(root, exclude=DATASET_VOLATILE)


def checkpoint_digest(pretrained: Path) -> str:
    """The digest of a trained policy (its weights, processors and config)."""
    return tree_digest(pretrained, include=CHECKPOINT_FILES)


@functools.cache
def source_digest(*paths: str) -> str:
    """The digest of the Python sources under ``paths`` (files or folders, relative to the repository).

    Computed once per process: a recipe asks for the same sources at every stage.
    """
    h = hashlib.sha256()
    for rel in paths:
        path = REPO / rel
        files = [path] if path.is_file() else sorted(path.rglob("*.py"))
        for f in files:
            h.update(f.relative_to(REPO).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def package_versions(*names: str) -> dict[str, str]:
    """Installed versions of the named distributions ("absent" where one is not installed); do not mutate."""
    out = {}
    for name in names:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def portable(args: Iterable[str], **roots: Path) -> list[str]:
    """``args`` with each root's path replaced by its name, so a moved work folder keeps its records."""
    out = []
    for arg in args:
        for name, root in roots.items():
            arg = arg.replace(str(root), name.upper())
        out.append(arg)
    return out


@dataclass(frozen=True)
class Stage:
    """One result of a work folder (a file or a folder) and the inputs it is made from (JSON values)."""

    result: Path
    inputs: dict[str, Any]

    @classmethod
    def with_versions(cls, result: Path, libraries: Iterable[str], **inputs: Any) -> Stage:
        """A stage whose inputs also hold the installed versions of ``libraries``."""
        return cls(result, {**inputs, "versions": package_versions(*libraries)})

    @property
    def record(self) -> Path:
        return self.result.parent / f"{self.result.name}.stage.json"

    def reusable(self, say: Callable[[str], None] | None = None) -> bool:
        """True when the result exists and was made from these inputs; otherwise delete it (and its record).

        ``say`` is told why a result that exists is not reused (no record, or which inputs changed).
        """
        if self.result.exists():
            made_from, now = self._recorded(), self._canonical()
            if made_from == now:
                return True
            if say is not None:
                if made_from is None:
                    say(f"{self.result}: no stage record (made before records, or cut short): redoing it")
                else:
                    changed = sorted(k for k in {*made_from, *now} if made_from.get(k) != now.get(k))
                    say(f"{self.result}: stale ({', '.join(changed)} changed): redoing it")
        self.clear()
        return False

    def clear(self) -> None:
        """Delete the result and its record."""
        self.record.unlink(missing_ok=True)
        if self.result.is_dir():
            shutil.rmtree(self.result)
        elif self.result.exists():
            self.result.unlink()

    def done(self) -> None:
        """Record the inputs of the result just made (written atomically)."""
        tmp = self.record.with_name(self.record.name + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps({"inputs": self._canonical()}, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, self.record)

    def _canonical(self) -> dict[str, Any]:
        return json.loads(json.dumps(self.inputs, sort_keys=True))  # tuples as lists, as the record has them

    def _recorded(self) -> dict[str, Any] | None:
        try:
            return json.loads(self.record.read_text())["inputs"]
        except (OSError, ValueError, KeyError):
            return None
