"""Components that are two or more cards stuck together.

Two closed tubes that share an edge (a file that welds two cards along a ring, or a
weld that joins them) make one component whose shared edges have four faces: it is
neither watertight nor a card, and both cards are lost to the recall. Such a component
falls apart, where only the edges of exactly two faces join faces, into pieces of which
two or more are closed on their own. That is what is counted as ``fused``: as well as
the faces can tell, the glue is not a card and each closed piece would have been one.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from pipeline.geometry.arrays import edge_keys, run_starts, sort_by_key

#: faces round an edge of a closed tube
MANIFOLD_USES = 2


def fused_components(
    faces: np.ndarray, face_component: np.ndarray, candidates: np.ndarray
) -> np.ndarray:
    """Which candidate components hold two or more closed pieces.

    Parameters
    ----------
    faces : (m, 3) int64
    face_component : (m,) int64
    candidates : (c,) bool
        The components to look at (the open ones: a watertight one is not fused).

    Returns
    -------
    fused : (c,) bool
    """
    c = len(candidates)
    fused = np.zeros(c, dtype=bool)
    idx = np.flatnonzero(candidates[face_component])
    if len(idx) < 2 * 4:  # two tetrahedra at the least
        return fused
    f = np.asarray(faces, dtype=np.int64)[idx]
    m = len(f)
    f0, f1, f2 = np.ascontiguousarray(f.T)
    base = int(f.max()) + 1
    order, ks = sort_by_key(edge_keys(f0, f1, f2, base))
    starts = run_starts(ks)
    uses = np.diff(np.append(starts, len(ks)))
    if not (uses > MANIFOLD_USES).any():
        return fused
    # pieces: faces joined through the edges of exactly two faces (half-edge h is of
    # face h % m)
    two = starts[uses == MANIFOLD_USES]
    fa, fb = order[two] % m, order[two + 1] % m
    graph = sp.coo_matrix((np.ones(len(two)), (fa, fb)), shape=(m, m)).tocsr()
    _, piece = connected_components(graph, directed=False)
    # a piece is closed when each of its edges has exactly two of its faces
    edge_of = np.repeat(np.arange(len(starts)), uses)  # edge of each sorted half-edge
    piece_edge = piece[order % m].astype(np.int64) * len(starts) + edge_of
    _, pe_keys = sort_by_key(piece_edge)
    pe_starts = run_starts(pe_keys)
    pe_uses = np.diff(np.append(pe_starts, len(pe_keys)))
    n_piece = int(piece.max()) + 1
    open_piece = np.zeros(n_piece, dtype=bool)
    open_piece[pe_keys[pe_starts[pe_uses != MANIFOLD_USES]] // len(starts)] = True
    piece_comp = np.zeros(n_piece, dtype=np.int64)
    piece_comp[piece] = face_component[idx]
    closed = np.bincount(piece_comp[~open_piece], minlength=c)
    return closed >= 2
