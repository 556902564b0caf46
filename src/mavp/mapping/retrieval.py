"""Global descriptors for cross-demonstration retrieval: a bag of visual words.

The vocabulary is learnt from the map's own reference features (k-means on a sample of
descriptors), so nothing is downloaded. Each image becomes an L2-normalised tf-idf histogram
(Sivic and Zisserman 2003); similarity is the cosine of two histograms.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mavp.mapping.features import Features

MAX_TRAINING_DESCRIPTORS = 40_000


@dataclass(frozen=True)
class Vocabulary:
    """words: (K, D) float32 cluster centres; idf: (K,) float32 inverse document frequency."""

    words: np.ndarray
    idf: np.ndarray

    def assign(self, descriptors: np.ndarray) -> np.ndarray:
        """(N,) int word of each descriptor (nearest centre, Euclidean)."""
        if len(descriptors) == 0:
            return np.zeros(0, int)
        d2 = (np.sum(self.words**2, 1)[None, :] - 2.0 * descriptors @ self.words.T)
        return np.argmin(d2, axis=1)

    def histogram(self, descriptors: np.ndarray) -> np.ndarray:
        """(K,) float32 tf-idf histogram, L2-normalised (zeros when there are no features)."""
        h = np.bincount(self.assign(descriptors), minlength=len(self.words)).astype(np.float32)
        h = h / max(h.sum(), 1.0) * self.idf
        n = np.linalg.norm(h)
        return h / n if n > 0 else h


def train_vocabulary(features: list[Features], num_words: int, seed: int = 0) -> Vocabulary:
    desc = np.concatenate([f.descriptors for f in features if len(f)]).astype(np.float32)
    rng = np.random.default_rng(seed)
    if len(desc) > MAX_TRAINING_DESCRIPTORS:
        desc = desc[rng.choice(len(desc), MAX_TRAINING_DESCRIPTORS, replace=False)]
    k = int(min(num_words, max(2, len(desc) // 4)))
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-4)
    _, _, centres = cv2.kmeans(desc, k, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    vocab = Vocabulary(centres.astype(np.float32), np.ones(k, np.float32))
    df = np.zeros(k)
    for f in features:
        df[np.unique(vocab.assign(f.descriptors))] += 1
    idf = np.log((len(features) + 1.0) / (df + 1.0)).astype(np.float32) + 1e-3
    return Vocabulary(vocab.words, idf)


@dataclass(frozen=True)
class GlobalDescriptors:
    """names: image names; vectors: (N, K) float32 unit rows; the vocabulary that made them."""

    names: list[str]
    vectors: np.ndarray
    vocabulary: Vocabulary

    def similarity(self) -> np.ndarray:
        """(N, N) cosine similarity of every pair of images."""
        return self.vectors @ self.vectors.T

    def save(self, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez(tmp, names=np.array(self.names), vectors=self.vectors,
                 words=self.vocabulary.words, idf=self.vocabulary.idf)
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> GlobalDescriptors:
        with np.load(path) as z:
            return cls([str(n) for n in z["names"]], z["vectors"],
                       Vocabulary(z["words"], z["idf"]))


def build_global_descriptors(features: dict[str, Features], num_words: int,
                             seed: int = 0) -> GlobalDescriptors:
    names = sorted(features)
    vocab = train_vocabulary([features[n] for n in names], num_words, seed)
    vectors = np.stack([vocab.histogram(features[n].descriptors) for n in names])
    return GlobalDescriptors(names, vectors.astype(np.float32), vocab)
