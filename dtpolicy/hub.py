"""Where a policy comes from: a local folder, the bundled zoo, or the Hugging Face Hub."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .config import CONFIG_NAME

ZOO_PATH_ENV = "DTPOLICY_ZOO_PATH"
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.\-]*/[\w.\-]+$")


class UnknownModelError(LookupError):
    """A name is neither a folder, a zoo entry nor a Hub repo id."""


@dataclass(frozen=True)
class Source:
    """A resolved policy location.

    Attributes:
        folder: local folder holding the files.
        kind: ``"local"``, ``"zoo"`` or ``"hub"``.
        name: what the user asked for (zoo name or repo id; absolute path for local).
        revision: the Hub commit the files were taken from (hub only).
    """

    folder: Path
    kind: str
    name: str
    revision: str | None = None

    @property
    def is_portable(self) -> bool:
        """Whether another machine can resolve this source by name."""
        return self.kind in ("zoo", "hub")


def zoo_folders() -> list[Path]:
    """Folders searched for zoo entries: the bundled zoo, then ``$DTPOLICY_ZOO_PATH`` entries."""
    folders = [Path(str(resources.files("dtpolicy.zoo")))]
    extra = os.environ.get(ZOO_PATH_ENV, "")
    folders += [Path(p) for p in extra.split(os.pathsep) if p]
    return folders


def zoo_entries() -> dict[str, Path]:
    """Every zoo name with its folder; earlier folders win on duplicate names."""
    entries: dict[str, Path] = {}
    for folder in zoo_folders():
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir()):
            if (entry / CONFIG_NAME).is_file():
                entries.setdefault(entry.name, entry)
    return entries


def available_models() -> list[str]:
    """Names accepted by ``DTPolicy.from_pretrained`` from the zoo (shared backbones are not listed)."""
    from .multitask import is_backbone_folder

    return sorted(name for name, folder in zoo_entries().items() if not is_backbone_folder(folder))


def resolve(name_or_path: str | os.PathLike, revision: str | None = None, cache_dir: str | None = None,
            token: str | bool | None = None, local_files_only: bool = False) -> Source:
    """Resolve, in order: an existing local folder, a zoo name, a Hub repo id.

    Hub downloads go through ``huggingface_hub.snapshot_download`` (its cache,
    revision pinning and ``HF_HUB_OFFLINE`` apply).
    """
    path = Path(name_or_path).expanduser()
    if path.is_dir():
        if not (path / CONFIG_NAME).is_file():
            raise UnknownModelError(f"folder {path} has no {CONFIG_NAME}: not a dtpolicy model folder")
        return Source(path.absolute(), "local", str(path.absolute()))
    name = str(name_or_path)
    entries = zoo_entries()
    if name in entries:
        if revision is not None:
            raise ValueError(f"zoo entry {name!r} has no revisions; pass revision only for Hub repo ids")
        return Source(entries[name], "zoo", name)
    if not _REPO_ID.match(name):
        raise UnknownModelError(
            f"{name!r} is not a folder, a zoo name or a Hub repo id ('owner/name'); "
            f"available zoo names: {sorted(entries) or 'none installed'}"
        )
    return _download(name, revision, cache_dir, token, local_files_only)


def _download(repo_id: str, revision: str | None, cache_dir: str | None, token: str | bool | None,
              local_files_only: bool) -> Source:
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import RepositoryNotFoundError, RevisionNotFoundError

    try:
        folder = Path(
            snapshot_download(repo_id, revision=revision, cache_dir=cache_dir, token=token,
                              local_files_only=local_files_only)
        )
    except RepositoryNotFoundError as exc:
        raise UnknownModelError(
            f"no Hub repo {repo_id!r} (and no zoo entry or local folder by that name; "
            f"zoo names: {available_models() or 'none installed'})"
        ) from exc
    except RevisionNotFoundError as exc:
        raise UnknownModelError(f"Hub repo {repo_id!r} has no revision {revision!r}") from exc
    if not (folder / CONFIG_NAME).is_file():
        raise UnknownModelError(f"Hub repo {repo_id!r} has no {CONFIG_NAME}: not a dtpolicy model")
    commit = folder.name if re.fullmatch(r"[0-9a-f]{40}", folder.name) else revision
    return Source(folder, "hub", repo_id, commit)
