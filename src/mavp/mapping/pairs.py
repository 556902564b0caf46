"""Stage 6: which reference images are matched with which.

Three sources, each switched by the variant (Table IV):
  - temporal: each image with its next ``temporal_window`` references of the same camera in
    the same demonstration;
  - retrieval: each image with its ``top_k`` most similar images (bag of words) from other
    demonstrations, the only links between demonstrations;
  - stereo: the left and right image of the same time step.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from mavp.mapping.layout import MapLayout, write_json
from mavp.mapping.retrieval import GlobalDescriptors


def temporal_pairs(refs: list[dict[str, Any]], window: int) -> set[tuple[str, str]]:
    seqs: dict[tuple[int, str], list[dict]] = defaultdict(list)
    for r in refs:
        seqs[(r["episode"], r["role"])].append(r)
    out = set()
    for seq in seqs.values():
        seq = sorted(seq, key=lambda r: r["frame"])
        for i, r in enumerate(seq):
            for s in seq[i + 1:i + 1 + window]:
                out.add(_key(r["name"], s["name"]))
    return out


def stereo_pairs(frames: list[dict[str, Any]]) -> set[tuple[str, str]]:
    return {_key(f["left"], f["right"]) for f in frames}


def retrieval_pairs(refs: list[dict[str, Any]], gd: GlobalDescriptors,
                    top_k: int) -> set[tuple[str, str]]:
    """Each image's ``top_k`` most similar images of other demonstrations."""
    episode = {r["name"]: r["episode"] for r in refs}
    index = {n: i for i, n in enumerate(gd.names)}
    names = [r["name"] for r in refs]
    idx = [index[n] for n in names]
    sim = gd.similarity()[idx][:, idx]
    eps = [episode[n] for n in names]
    out = set()
    for i, n in enumerate(names):
        order = sim[i].argsort()[::-1]
        picked = 0
        for j in order:
            if picked >= top_k:
                break
            if eps[j] == eps[i]:
                continue
            out.add(_key(n, names[j]))
            picked += 1
    return out


def _key(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a < b else (b, a)


def select_pairs(refs: dict[str, Any], gd: GlobalDescriptors | None, temporal: bool,
                 retrieval: bool, stereo: bool, temporal_window: int,
                 top_k: int) -> dict[tuple[str, str], list[str]]:
    """Unordered image pairs -> the sources that chose them ("temporal", "retrieval",
    "stereo")."""
    sources: dict[str, set[tuple[str, str]]] = {}
    if temporal:
        sources["temporal"] = temporal_pairs(refs["images"], temporal_window)
    if retrieval:
        if gd is None:
            raise ValueError("retrieval pairs need global descriptors")
        sources["retrieval"] = retrieval_pairs(refs["images"], gd, top_k)
    if stereo:
        sources["stereo"] = stereo_pairs(refs["frames"])
    out: dict[tuple[str, str], list[str]] = defaultdict(list)
    for src, pairs in sources.items():
        for p in sorted(pairs):
            out[p].append(src)
    return dict(sorted(out.items()))


def write_pairs(layout: MapLayout, pairs: dict[tuple[str, str], list[str]]) -> Path:
    """pairs.txt (COLMAP's "name0 name1" lines) and pairs.json (counts and sources)."""
    tmp = layout.pairs_path.with_name(".pairs.txt.tmp")
    tmp.write_text("".join(f"{a} {b}\n" for a, b in pairs))
    tmp.replace(layout.pairs_path)
    counts: dict[str, int] = defaultdict(int)
    for srcs in pairs.values():
        for s in srcs:
            counts[s] += 1
    write_json(layout.pairs_info_path, {"pairs": len(pairs), "by_source": dict(counts),
                                        "list": [[a, b, s] for (a, b), s in pairs.items()]})
    return layout.pairs_path


def read_pairs(layout: MapLayout) -> dict[tuple[str, str], list[str]]:
    info = json.loads(layout.pairs_info_path.read_text())
    return {(a, b): s for a, b, s in info["list"]}
