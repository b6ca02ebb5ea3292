"""Labelled collections of mesh files: a ``labels.csv`` manifest or one folder per class.

Two layouts are read by :func:`load_dataset`:

Manifest
    A CSV file whose header contains ``path`` and ``label`` (other columns are ignored).
    Paths are relative to the manifest's folder unless absolute. Labels are kept as strings
    (``"00"`` stays ``"00"``); surrounding whitespace of a field is stripped. Items keep the
    manifest's row order. A folder that contains a ``labels.csv`` is read through it.
Class folders
    A folder with one subfolder per class (the subfolder name is the label); the mesh files
    directly inside each subfolder (any extension of :func:`rmvm.mesh_io.mesh_formats`) are its
    items. Classes and files are sorted by name, so the order is deterministic. Hidden
    entries (starting with ``.``) are ignored.
"""

from __future__ import annotations

import csv
import logging
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import overload

from rmvm._errors import DatasetError
from rmvm.mesh_io import mesh_file_format

__all__ = ["MANIFEST_NAME", "Dataset", "DatasetItem", "load_dataset"]

log = logging.getLogger("rmvm.datasets")

#: Name of the manifest looked for when :func:`load_dataset` is given a folder.
MANIFEST_NAME = "labels.csv"


@dataclass(frozen=True)
class DatasetItem:
    """One labelled mesh file.

    Attributes
    ----------
    path : pathlib.Path
        The mesh file (relative manifest paths are joined to the manifest's folder).
    label : str
        Its class label, exactly as written.
    """

    path: Path
    label: str


@dataclass(frozen=True)
class Dataset(Sequence[DatasetItem]):
    """An ordered, immutable sequence of :class:`DatasetItem`.

    Attributes
    ----------
    items : tuple of DatasetItem
    root : pathlib.Path
        The folder the dataset was read from (the manifest's folder for a manifest).
    """

    items: tuple[DatasetItem, ...]
    root: Path

    @property
    def paths(self) -> list[Path]:
        """The mesh file of each item, in order."""
        return [it.path for it in self.items]

    @property
    def labels(self) -> list[str]:
        """The label of each item, in order."""
        return [it.label for it in self.items]

    @property
    def classes(self) -> list[str]:
        """The distinct labels, sorted."""
        return sorted({it.label for it in self.items})

    def __len__(self) -> int:
        return len(self.items)

    @overload
    def __getitem__(self, index: int) -> DatasetItem: ...

    @overload
    def __getitem__(self, index: slice) -> Dataset: ...

    def __getitem__(self, index: int | slice) -> DatasetItem | Dataset:
        if isinstance(index, slice):
            return Dataset(self.items[index], self.root)
        return self.items[index]

    def __iter__(self) -> Iterator[DatasetItem]:
        return iter(self.items)

    def subset(self, indices: Iterable[int]) -> Dataset:
        """The items at ``indices`` (e.g. a train or test split), in that order.

        Parameters
        ----------
        indices : iterable of int, shape (k,)

        Returns
        -------
        Dataset
        """
        return Dataset(tuple(self.items[int(i)] for i in indices), self.root)


def _read_manifest(manifest: Path) -> Dataset:
    where = str(manifest)
    root = manifest.parent
    try:
        with open(manifest, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            while header is not None and not any(c.strip() for c in header):
                header = next(reader, None)  # leading blank lines
            if header is None:
                raise DatasetError(f"{where}: manifest is empty")
            names = [c.strip().lower() for c in header]
            missing = [c for c in ("path", "label") if c not in names]
            if missing:
                raise DatasetError(
                    f"{where}: manifest header must contain 'path' and 'label' columns; "
                    f"missing {', '.join(missing)} (header: {','.join(header)})"
                )
            ip, il = names.index("path"), names.index("label")
            items: list[DatasetItem] = []
            seen: set[Path] = set()
            for row in reader:
                line = reader.line_num
                if not any(c.strip() for c in row):
                    continue
                if len(row) <= max(ip, il) or not row[ip].strip() or not row[il].strip():
                    raise DatasetError(
                        f"{where}: line {line}: row has a missing 'path' or 'label' field: "
                        f"{','.join(row)}"
                    )
                rel = Path(row[ip].strip())
                path = rel if rel.is_absolute() else root / rel
                if not path.is_file():
                    raise DatasetError(
                        f"{where}: line {line}: listed mesh file does not exist: {path}"
                    )
                if path in seen:
                    log.warning("%s: line %d: %s is listed more than once", where, line, path)
                seen.add(path)
                items.append(DatasetItem(path, row[il].strip()))
    except OSError as exc:
        raise DatasetError(f"{where}: cannot be read: {exc}") from exc
    except (csv.Error, UnicodeDecodeError) as exc:
        raise DatasetError(f"{where}: is not a readable CSV manifest: {exc}") from exc
    if not items:
        raise DatasetError(f"{where}: manifest lists no meshes")
    return Dataset(tuple(items), root)


def _read_folders(folder: Path) -> Dataset:
    where = str(folder)
    classes = sorted(
        (d for d in folder.iterdir() if d.is_dir() and not d.name.startswith(".")),
        key=lambda d: d.name,
    )
    if not classes:
        raise DatasetError(
            f"{where}: has no class subfolders (and no {MANIFEST_NAME} manifest); expected "
            "one subfolder of mesh files per class"
        )
    items: list[DatasetItem] = []
    for d in classes:
        files = sorted(
            (
                f
                for f in d.iterdir()
                if f.is_file() and not f.name.startswith(".") and mesh_file_format(f)
            ),
            key=lambda f: f.name,
        )
        if not files:
            log.warning("%s: class folder %r has no mesh files; skipped", where, d.name)
        items.extend(DatasetItem(f, d.name) for f in files)
    if not items:
        raise DatasetError(f"{where}: no mesh files found in its class subfolders")
    return Dataset(tuple(items), folder)


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a labelled dataset from a manifest file or a folder of class folders.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV manifest with ``path`` and ``label`` columns, a folder containing
        ``labels.csv``, or a folder with one subfolder of mesh files per class.

    Returns
    -------
    Dataset
        Manifest order for a manifest; sorted by class then file name for folders.

    Raises
    ------
    DatasetError
        With the path and the reason: missing path, manifest without ``path``/``label``
        columns, empty manifest, a row with a missing field (with its line number), a listed
        mesh file that does not exist, or a folder without class subfolders or mesh files.
    """
    p = Path(os.fspath(path))
    if not p.exists():
        raise DatasetError(f"{p}: does not exist")
    if p.is_dir():
        manifest = p / MANIFEST_NAME
        if manifest.is_file():
            return _read_manifest(manifest)
        return _read_folders(p)
    return _read_manifest(p)
