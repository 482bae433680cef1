"""The figures' files: each planned figure drawn into the bytes of a file (the same
profile, the same bytes), and written into a folder, all or none."""

from __future__ import annotations

import io
import os
from pathlib import Path

from ..errors import UserError
from ..util.files import cannot, create_folder, path_kind, write_all
from .figures import NAME_MAX, Planned


def rendered(planned: list[Planned], fmt: str) -> list[tuple[str, bytes]]:
    """Each planned figure as a file's name and bytes, in ``fmt`` (one of FORMATS)."""
    import matplotlib

    # No date, software version or random ids in the files: the same profile, the same bytes.
    metadata = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}[fmt]
    files = []
    with matplotlib.rc_context({"svg.hashsalt": "sg2vec-edge"}):
        for item in planned:
            buffer = io.BytesIO()
            item.draw().savefig(buffer, format=fmt, dpi=110, metadata=metadata)
            files.append((f"{item.name}.{fmt}", buffer.getvalue()))
    return files


def write_figures(files: list[tuple[str, bytes]], out: Path) -> list[Path]:
    """The figures into ``out``, all or none. A figure is drawn again from its profile
    at will, so an older one of the same name is replaced (a profile never is)."""
    for name, _ in files:
        if len(name.encode()) > NAME_MAX:
            raise UserError(
                f"a figure's name would be {name[:40]}..., longer than a file's name may be: rename the profile"
            )
        if path_kind(out / name, "--out") not in ("file", "missing"):
            raise UserError(f"{out / name} is not a file: move it away or choose another --out")
    try:
        created = create_folder(out)
    except OSError as exc:
        raise cannot("create", out, exc, "choose another --out") from exc

    def place(temporary: str, number: int) -> Path:
        final = out / files[number][0]
        try:
            os.replace(temporary, final)
        except OSError as exc:
            raise cannot("write", final, exc, "choose another --out") from exc
        return final

    return write_all(out, [content for _, content in files], place, created, ".figure-", "write a figure into")
