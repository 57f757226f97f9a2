"""Sparse SCM node storage: square tiles of nodes, allocated when a node is first hit.

A node (i, j) sits at (i*delta, j*delta) on the flat initial surface z = 0. Nodes are grouped
into tiles of ``TILE x TILE``; a tile is allocated from a pool the first time one of its nodes
is hit, and found again through an open-addressing hash table keyed by the tile index. Memory
therefore grows with the area the wheels touched, never with the length of the course.

Everything the numba kernels need is in plain arrays, held together by :class:`SoilGrid`.
The kernels never allocate: when the pool or the hash table runs out they return
``STATUS_GRID_FULL`` and the caller grows the storage with :meth:`SoilGrid.grow` and resumes.
"""

from __future__ import annotations

import numpy as np

from ac2mpc.errors import check_range
from ac2mpc.jit import inline_kernel, kernel, layout

TILE_BITS = 4
TILE = 1 << TILE_BITS  # nodes per tile side
TILE_MASK = TILE - 1
TILE_NODES = TILE * TILE

# Per-node fields, in the order they are stored.
N = layout("Node",
           "LEVEL",  # current surface level [m] (initial level is 0; ruts are negative)
           "SPLASTIC",  # plastic sinkage [m]
           "SYIELD",  # yield pressure: largest Bekker pressure reached [Pa]
           "KSHEAR",  # accumulated shear displacement j [m]; never reset (multi-pass effect)
           "TOUCHED")  # 1.0 once the node has carried load

EMPTY_KEY = np.iinfo(np.int64).min
META = layout("GridMeta",
              "TILES",  # tiles allocated
              "TOUCHED",  # nodes that carried load at least once
              "HASH_USED")  # occupied hash slots

STATUS_OK = 0
STATUS_GRID_FULL = 1

_HASH_MULT = np.uint64(0x9E3779B97F4A7C15)


@inline_kernel
def tile_key(ti: int, tj: int) -> int:
    return (np.int64(ti) << np.int64(32)) ^ (np.int64(tj) & np.int64(0xFFFFFFFF))


@inline_kernel
def _hash_start(key: int, mask: int) -> int:
    h = np.uint64(key) * _HASH_MULT
    return np.int64(h >> np.uint64(40)) & mask


@inline_kernel
def find_tile(keys, slots, key) -> int:
    """Pool slot of the tile with ``key``, or -1 if it was never allocated."""
    mask = keys.shape[0] - 1
    pos = _hash_start(key, mask)
    while True:
        k = keys[pos]
        if k == key:
            return slots[pos]
        if k == EMPTY_KEY:
            return -1
        pos = (pos + 1) & mask


@inline_kernel
def find_or_add_tile(keys, slots, data, meta, key) -> int:
    """Pool slot of the tile with ``key``, allocating it if needed; -2 if storage is full."""
    mask = keys.shape[0] - 1
    pos = _hash_start(key, mask)
    while True:
        k = keys[pos]
        if k == key:
            return slots[pos]
        if k == EMPTY_KEY:
            break
        pos = (pos + 1) & mask
    n = meta[META.TILES]
    # Keep the table at most half full so probes stay short.
    if n >= data.shape[0] or 2 * (meta[META.HASH_USED] + 1) > keys.shape[0]:
        return -2
    keys[pos] = key
    slots[pos] = n
    meta[META.TILES] = n + 1
    meta[META.HASH_USED] += 1
    data[n, :, :] = 0.0
    return n


@kernel
def _rehash(old_keys, old_slots, keys, slots):
    mask = keys.shape[0] - 1
    for p in range(old_keys.shape[0]):
        k = old_keys[p]
        if k == EMPTY_KEY:
            continue
        pos = _hash_start(k, mask)
        while keys[pos] != EMPTY_KEY:
            pos = (pos + 1) & mask
        keys[pos] = k
        slots[pos] = old_slots[p]


class SoilGrid:
    """The touched part of an SCM node grid.

    ``spacing`` is the node spacing delta [m] (Chrono's default for the HMMWV: 0.05 m).
    """

    def __init__(self, spacing: float = 0.05, initial_tiles: int = 64) -> None:
        self.spacing = check_range("grid spacing", spacing, 0.005, 0.5, unit="m")
        self._initial_tiles = max(int(initial_tiles), 4)
        self.reset()

    def reset(self) -> None:
        """Forget every deformation: a fresh, flat soil."""
        n = self._initial_tiles
        self.data = np.zeros((n, TILE_NODES, N.SIZE))
        cap = 1
        while cap < 4 * n:
            cap *= 2
        self.keys = np.full(cap, EMPTY_KEY, dtype=np.int64)
        self.slots = np.full(cap, -1, dtype=np.int64)
        self.meta = np.zeros(META.SIZE, dtype=np.int64)

    @property
    def tiles(self) -> int:
        return int(self.meta[META.TILES])

    @property
    def nodes_touched(self) -> int:
        """Nodes that have carried load at least once (Chrono's 'nodes modified')."""
        return int(self.meta[META.TOUCHED])

    @property
    def nbytes(self) -> int:
        return self.data.nbytes + self.keys.nbytes + self.slots.nbytes

    def free_tiles(self) -> int:
        by_pool = self.data.shape[0] - self.tiles
        by_hash = self.keys.shape[0] // 2 - int(self.meta[META.HASH_USED])
        return min(by_pool, by_hash)

    def ensure_free(self, tiles: int) -> None:
        """Grow until at least ``tiles`` more tiles can be allocated without growing."""
        while self.free_tiles() < tiles:
            self.grow()

    def grow(self) -> None:
        """Double the pool and the hash table (amortised O(1) per tile)."""
        n = self.data.shape[0]
        data = np.zeros((2 * n, TILE_NODES, N.SIZE))
        data[:n] = self.data
        self.data = data
        cap = 2 * self.keys.shape[0]
        keys = np.full(cap, EMPTY_KEY, dtype=np.int64)
        slots = np.full(cap, -1, dtype=np.int64)
        _rehash(self.keys, self.slots, keys, slots)
        self.keys, self.slots = keys, slots

    def node(self, i: int, j: int) -> np.ndarray:
        """The fields of node (i, j) (a copy; zeros if never touched)."""
        slot = find_tile(self.keys, self.slots, tile_key(i >> TILE_BITS, j >> TILE_BITS))
        if slot < 0:
            return np.zeros(N.SIZE)
        return self.data[slot, ((i & TILE_MASK) << TILE_BITS) | (j & TILE_MASK)].copy()

    def state_arrays(self) -> tuple[np.ndarray, ...]:
        return self.keys, self.slots, self.data, self.meta
