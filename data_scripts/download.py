"""Resumable downloads and atomic archive extraction for the real datasets (MonoIndoor Sec. 4).

``python data_scripts/download.py URL DEST [--sha256 HEX | --md5 HEX]``

* Resume: bytes go to ``DEST.part``; a re-run asks the server for the rest (HTTP Range). A server that ignores
  Range restarts the file from zero.
* Progress: a tqdm bar. Checksums: sha256 / md5 where the source publishes one (NYUv2, EuRoC, 7-Scenes and TUM
  publish none, so their files are checked by size and by opening the archive).
* Atomic: ``DEST`` appears only complete and verified (os.replace of the .part); a failed checksum deletes the part.
* Extraction (:func:`extract`) unpacks into a hidden temporary folder beside the target, then moves the entries
  into place and writes a marker, so an interrupted extraction leaves nothing half-written behind.
User errors print one line to stderr and exit 2 (:func:`cli`).
"""
from __future__ import annotations

import hashlib
import http.client
import os
import shutil
import sys
import tarfile
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
import zipfile

__all__ = ["download", "verify", "extract", "cli", "UserError"]

CHUNK = 1 << 20


class UserError(Exception):
    """A problem the user can fix (bad path, failed checksum, unreachable URL): one line, no traceback."""


def verify(path, sha256: str | None = None, md5: str | None = None) -> None:
    """Raise ValueError when ``path``'s digest differs from the given one (no-op without a checksum)."""
    for name, want in (("sha256", sha256), ("md5", md5)):
        if not want:
            continue
        h = hashlib.new(name)
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(CHUNK), b""):
                h.update(block)
        if h.hexdigest().lower() != want.lower():
            raise ValueError(f"{path}: {name} mismatch: expected {want.lower()}, got {h.hexdigest()}")


def download(url: str, dest, sha256: str | None = None, md5: str | None = None, size: int | None = None,
             progress: bool = True, retries: int = 3, timeout: float = 60.0) -> str:
    """Fetch ``url`` to ``dest`` (resuming ``dest.part``), verify, rename atomically. Returns ``dest``.

    An existing ``dest`` is verified (checksum / size) and kept. ``size`` (bytes) is checked when given.
    """
    from tqdm.auto import tqdm
    dest = os.fspath(dest)
    if os.path.isdir(dest):
        name = os.path.basename(urllib.parse.urlsplit(url).path) or "FILE"
        raise UserError(f"{dest} is a folder: give the file to write, e.g. {os.path.join(dest, name)}")
    if os.path.isfile(dest):
        if size is not None and os.path.getsize(dest) != size:
            raise ValueError(f"{dest}: exists with {os.path.getsize(dest)} bytes, expected {size}; delete it")
        try:
            verify(dest, sha256, md5)
        except ValueError as e:
            raise ValueError(f"{e} (an existing file: delete it to download again)") from None
        return dest
    os.makedirs(os.path.dirname(os.path.abspath(dest)), exist_ok=True)
    part = dest + ".part"
    for attempt in range(retries + 1):
        offset = os.path.getsize(part) if os.path.isfile(part) else 0
        req = urllib.request.Request(url, headers={"Range": f"bytes={offset}-"} if offset else {})
        try:
            with urllib.request.urlopen(req, timeout=timeout) as resp:
                status = resp.status
                if offset and status != 206:  # server ignored Range: start again
                    offset = 0
                length = resp.headers.get("Content-Length")
                total = offset + int(length) if length is not None else None
                with open(part, "ab" if offset else "wb") as fh, tqdm(
                        total=total, initial=offset, unit="B", unit_scale=True, unit_divisor=1024,
                        desc=os.path.basename(dest), disable=not progress, leave=False) as bar:
                    for block in iter(lambda: resp.read(CHUNK), b""):
                        fh.write(block)
                        bar.update(len(block))
                if total is not None and os.path.getsize(part) < total:
                    raise urllib.error.URLError(f"connection closed at {os.path.getsize(part)} of {total} bytes")
            break
        except urllib.error.HTTPError as e:
            if e.code == 416 and offset:  # nothing after the part: complete, unless the server says another size
                whole = (e.headers.get("Content-Range") or "").rpartition("/")[2]
                if not whole.isdigit() or int(whole) == offset:
                    break
                os.remove(part)  # longer than the file (a changed file or another one): start again
                if attempt < retries:
                    continue
                raise UserError(f"download failed: {url}: the partial download was {offset} bytes, longer than "
                                f"the file ({whole} bytes); removed it, re-run to fetch it again") from None
            raise UserError(f"download failed: {url}: HTTP {e.code} {e.reason}") from None
        except (urllib.error.URLError, TimeoutError, ConnectionError, http.client.HTTPException) as e:
            if attempt == retries:
                resume = f" (re-run to resume from {part})" if os.path.isfile(part) and os.path.getsize(part) \
                    else " (re-run to try again)"
                raise UserError(f"download failed after {retries + 1} tries: {url}: {e}{resume}") from None
            time.sleep(min(2 ** attempt, 10))
    got = os.path.getsize(part)
    if size is not None and got != size:
        raise ValueError(f"{part}: {got} bytes, expected {size} (re-run to resume)")
    try:
        verify(part, sha256, md5)
    except ValueError as e:
        os.remove(part)
        raise ValueError(f"{e}; removed the corrupt download, re-run to fetch it again") from None
    os.replace(part, dest)
    return dest


def _safe_members(names, archive):
    for n in names:
        if os.path.isabs(n) or ".." in n.replace("\\", "/").split("/"):
            raise ValueError(f"{archive}: unsafe path in archive: {n!r}")


def extract(archive, out_dir, progress: bool = True) -> str:
    """Unpack a .zip / .tar / .tar.gz / .tgz into ``out_dir`` atomically; skipped when already done (marker file
    ``out_dir/.<archive name>.done``). ValueError for a missing marker-less partial archive or a corrupt one."""
    archive, out_dir = os.fspath(archive), os.fspath(out_dir)
    if not os.path.isfile(archive):
        part = archive + ".part"
        hint = f" (only a partial download {part} exists; re-run the download)" if os.path.isfile(part) else ""
        raise FileNotFoundError(f"archive not found: {archive}{hint}")
    marker = os.path.join(out_dir, f".{os.path.basename(archive)}.done")
    if os.path.isfile(marker):
        return out_dir
    os.makedirs(out_dir, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".extract-", dir=out_dir)
    try:
        try:
            if zipfile.is_zipfile(archive):
                with zipfile.ZipFile(archive) as z:
                    _safe_members(z.namelist(), archive)
                    bad = z.testzip()
                    if bad is not None:
                        raise ValueError(f"{archive}: corrupt member {bad!r}")
                    z.extractall(tmp)
            elif tarfile.is_tarfile(archive):
                with tarfile.open(archive) as t:
                    members = t.getmembers()
                    _safe_members([m.name for m in members], archive)
                    kw = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
                    t.extractall(tmp, members=[m for m in members if m.isfile() or m.isdir()], **kw)
            else:
                raise ValueError(f"{archive}: not a zip or tar archive (corrupt or partly downloaded?)")
        except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError) as e:
            raise ValueError(f"{archive}: corrupt or partly downloaded archive ({type(e).__name__}: {e})") from None
        for name in os.listdir(tmp):
            target = os.path.join(out_dir, name)
            if os.path.isdir(target) and os.path.isdir(os.path.join(tmp, name)):
                _merge(os.path.join(tmp, name), target)
            else:
                os.replace(os.path.join(tmp, name), target)
        with open(marker, "w") as fh:
            fh.write(os.path.basename(archive) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _merge(src: str, dst: str) -> None:
    """Move the tree ``src`` into the existing folder ``dst`` (files replace same-named files)."""
    for name in os.listdir(src):
        s, d = os.path.join(src, name), os.path.join(dst, name)
        if os.path.isdir(s) and os.path.isdir(d):
            _merge(s, d)
        else:
            os.replace(s, d)


def cli(main) -> None:
    """Run ``main()``; user errors (ValueError, FileNotFoundError, PermissionError, UserError, KeyboardInterrupt)
    -> one line on stderr and exit code 2 (130 for Ctrl-C), no traceback."""
    try:
        code = main()
    except KeyboardInterrupt:
        print("interrupted; re-run the same command to resume", file=sys.stderr)
        sys.exit(130)
    except (ValueError, FileNotFoundError, NotADirectoryError, PermissionError, UserError) as e:
        msg = str(e).replace("\n", " ")
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code or 0)


def _main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url")
    p.add_argument("dest")
    p.add_argument("--sha256")
    p.add_argument("--md5")
    p.add_argument("--extract-to", help="also unpack the archive into this folder")
    a = p.parse_args(argv)
    path = download(a.url, a.dest, a.sha256, a.md5)
    if a.extract_to:
        extract(path, a.extract_to)
    print(path)
    return 0


if __name__ == "__main__":
    cli(_main)
