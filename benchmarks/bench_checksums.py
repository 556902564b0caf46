"""Benchmark of content checksums on a recorded dataset: what hashing costs when a file is
written, when a dataset is opened, and when `mavp dataset verify` hashes everything.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_checksums.py DATA
        [--repeats 3] [--out out/bench/bench_checksums.json]

DATA is a recorded dataset (the figures in docs/results/results.md used
``mavp sim record --episodes 20``). It is copied into a temporary folder first, so nothing is
written into DATA; a dataset recorded before mavp recorded checksums is stamped there (timed).
Measured, with the files in the page cache (the case right after writing, and for repeated
opens; the bench does not drop the cache, which would disturb everything else on the host):

- write: each file's bytes written and fsynced under a temporary name, plain and with the
  sha256 of the bytes taken as they are written (``mavp.integrity.write_hashed``, the data and
  ground-truth parquet files), and the sha256 of a file read back right after it was written
  (the videos, which the encoder writes itself);
- open: ``Dataset(DATA)`` with checksums checked, the first time in a process and again (the
  per-process cache by size, mtime and inode), against ``Dataset(DATA, verify=False)`` (the
  size check alone);
- verify: ``Dataset.verify()``, every file hashed (``mavp dataset verify``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from mavp.data import Dataset
from mavp.data.checksums import VERIFIED, DatasetChecksums, meta_files, stamp_dataset
from mavp.integrity import sha256_bytes, sha256_file, write_hashed
from mavp.provenance import dependency_versions, machine_info


def _best(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times), times


def _write_plain(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path, help="a recorded dataset (read only; copied first)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="out/bench/bench_checksums.json")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="bench_checksums-") as tmp:
        root = Path(tmp) / "data"
        shutil.copytree(args.data, root, ignore=shutil.ignore_patterns(".staging"))
        res: dict = {"schema": "mavp.bench/checksums/1", "data": str(args.data),
                     "date": time.strftime("%Y-%m-%d %H:%M"), "machine": machine_info(),
                     "versions": dependency_versions(), "repeats": args.repeats}
        stamped_s = None
        if DatasetChecksums.load(root) is None:
            t = time.perf_counter()
            stamp_dataset(root, Dataset(root, verify=False).episode_relpaths())
            stamped_s = time.perf_counter() - t
        plain = Dataset(root, verify=False)
        episodes = plain.episode_relpaths()
        episode_rel = [rel for rels in episodes.values() for rel in rels]
        meta_rel = meta_files(root)
        sizes = {rel: (root / rel).stat().st_size for rel in [*episode_rel, *meta_rel]}
        total_mb = sum(sizes.values()) / 1e6
        res["dataset"] = {"episodes": len(episodes), "episode_files": len(episode_rel),
                          "meta_files": len(meta_rel), "total_mb": total_mb,
                          "video_mb": sum(s for r, s in sizes.items() if r.endswith(".mp4")) / 1e6,
                          "stamp_s": stamped_s}

        # --- write: plain vs hashed, per file, into a scratch folder on the same filesystem
        scratch = Path(tmp) / "scratch"
        scratch.mkdir()
        blobs = {rel: (root / rel).read_bytes() for rel in episode_rel}

        def write_all(hashed: bool) -> None:
            for k, data in enumerate(blobs.values()):
                path = scratch / f"{k}.bin"
                if hashed:
                    write_hashed(path, data)
                else:
                    _write_plain(path, data)

        def hash_in_memory() -> None:
            for data in blobs.values():
                sha256_bytes(data)

        def hash_after_write() -> None:   # what the writer does for an encoded video
            for k in range(len(blobs)):
                sha256_file(scratch / f"{k}.bin")

        write_plain_s, _ = _best(lambda: write_all(False), args.repeats)
        write_hashed_s, _ = _best(lambda: write_all(True), args.repeats)
        hash_mem_s, _ = _best(hash_in_memory, args.repeats)
        hash_file_s, _ = _best(hash_after_write, args.repeats)
        res["write"] = {"plain_s": write_plain_s, "hashed_s": write_hashed_s,
                        "sha256_in_memory_s": hash_mem_s, "sha256_read_back_s": hash_file_s,
                        "sha256_mb_per_s": total_mb / hash_mem_s if hash_mem_s else None,
                        "per_episode_ms": 1e3 * hash_file_s / max(1, len(episodes))}

        # --- open: first open in a process, a cached reopen, and the size check alone
        def open_first() -> None:
            VERIFIED.clear()   # as a fresh process
            Dataset(root)

        open_first_s, open_first_all = _best(open_first, args.repeats)
        Dataset(root)
        open_cached_s, _ = _best(lambda: Dataset(root), args.repeats)
        open_plain_s, _ = _best(lambda: Dataset(root, verify=False), args.repeats)
        res["open"] = {"verified_first_s": open_first_s, "verified_first_all_s": open_first_all,
                       "verified_cached_s": open_cached_s, "size_check_only_s": open_plain_s}

        # --- verify: every file hashed
        def verify() -> None:
            meta, _files, problems = Dataset(root, verify=False).verify()
            assert meta is None and not any(problems.values()), (meta, problems)

        verify_s, verify_all = _best(verify, args.repeats)
        res["verify"] = {"s": verify_s, "all_s": verify_all, "mb_per_s": total_mb / verify_s}

    n = res["dataset"]["episodes"]
    print(f"{args.data}: {n} episodes, {res['dataset']['episode_files']} episode files + "
          f"{res['dataset']['meta_files']} meta files, {total_mb:.1f} MB "
          f"({res['dataset']['video_mb']:.1f} MB video)")
    if stamped_s is not None:
        print(f"stamped (recorded before checksums): {stamped_s:.3f} s")
    w = res["write"]
    print(f"write all episode files: plain {w['plain_s']:.3f} s, hashed as written {w['hashed_s']:.3f} s "
          f"(+{100 * (w['hashed_s'] / w['plain_s'] - 1):.1f}%); sha256 in memory {w['sha256_in_memory_s']:.3f} s "
          f"({w['sha256_mb_per_s']:.0f} MB/s), read back after writing {w['sha256_read_back_s']:.3f} s "
          f"({w['per_episode_ms']:.1f} ms per episode)")
    o = res["open"]
    print(f"open: verified {o['verified_first_s']:.3f} s the first time in a process, {o['verified_cached_s']:.4f} s "
          f"cached; size check only {o['size_check_only_s']:.4f} s")
    print(f"verify (every file hashed): {res['verify']['s']:.3f} s ({res['verify']['mb_per_s']:.0f} MB/s)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
