"""``sitcost root copy``: a processed data root copied to a bucket on the test S3 server and
back is the same files, and stays a data root the commands read."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.interfaces.cli import main
from pipeline.interfaces.commands import root
from pipeline.interfaces.commands.root import copy_root


def _files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def test_a_root_copied_to_a_bucket_and_back_is_the_same_files(
    small_dataset: DataPaths, s3_root: str, tmp_path: Path
) -> None:
    store = Store(s3_root)
    local = _files(small_dataset.root)
    copied = list(copy_root(small_dataset.root, store))
    assert sorted(copied) == sorted(local)
    assert {n: store.read_bytes(n) for n in store.list()} == local
    # what says "finished" lands last: the manifests, then the version pointer
    manifests = [i for i, n in enumerate(copied) if n.startswith("manifests/")]
    assert manifests and max(manifests) < copied.index("compact/current.json")
    assert copied.index("compact/current.json") == len(copied) - 1
    twin = Store(s3_root + "-twin")  # bucket to bucket: server-side copies
    list(copy_root(store, twin))
    back = tmp_path / "back"
    list(copy_root(twin, back))
    assert _files(back) == local


def test_a_copy_never_merges_into_a_root_that_has_data(
    small_dataset: DataPaths, s3_root: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["root", "copy", str(small_dataset.root), s3_root]) == 0
    assert capsys.readouterr().out.startswith("copied ")
    assert main(["root", "copy", str(small_dataset.root), s3_root]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty" in err and s3_root in err
    assert main(["root", "copy", str(tmp_path / "none"), s3_root + "x"]) == 2
    assert "no such data root" in capsys.readouterr().err


def test_copied_objects_keep_an_etag_that_is_their_md5_or_their_parts(
    small_raw: Path, s3_root: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each object copied alone (as a large one is): uploaded in one PUT, its ETag is its MD5;
    copied bucket to bucket, a single-part object keeps it and a multipart one keeps its
    parts' ETag."""
    monkeypatch.setattr(root, "BATCH_BYTES", 1)
    src = tmp_path / "src"
    (src / "raw").mkdir(parents=True)
    bags = sorted(small_raw.glob("*.mcap"))[:2]
    for f in bags:
        (src / "raw" / f.name).write_bytes(f.read_bytes())
    store = Store(s3_root)
    list(copy_root(src, store))
    tags = {n: st.tag for n, st in store.list().items()}
    assert tags == {f"raw/{f.name}": hashlib.md5(f.read_bytes()).hexdigest() for f in bags}
    big = tmp_path / "big.bin"
    big.write_bytes(bytes(range(256)) * (11 << 12))  # 11 MiB: three 5 MiB parts
    store.fs.put_file(str(big), store.key("raw/big.mcap"), chunksize=5 << 20)
    multipart = store.stat("raw/big.mcap")
    assert multipart is not None and multipart.tag.endswith("-3")
    twin = Store(s3_root + "-twin")
    list(copy_root(store, twin))
    assert {n: st.tag for n, st in twin.list().items()} == {
        **tags,
        "raw/big.mcap": multipart.tag,
    }
