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


MAX_SOIL_BYTES = 512 * 2**20
"""Default bound of a grid's storage (node pool and hash table) [bytes]: 32,768 tiles of
16 x 16 nodes, about 26 km of single-track driving on fresh soil. While the pool doubles,
the old and the new pool exist together: at most 1.5 times this for a moment."""


class SoilGrid:
    """The touched part of an SCM node grid, in storage that stays under ``max_bytes``.

    ``spacing`` is the node spacing delta [m] (Chrono's default for the HMMWV: 0.05 m).
    The pool of tiles doubles as the vehicle touches new ground; when doubling would pass
    ``max_bytes``, the tiles farthest from the vehicle are forgotten instead (half the
    pool): their soil is fresh again if the vehicle ever comes back. Ruts near the vehicle,
    where it may pass again, are kept (with the default bound, everything within about
    13 km of track).
    """

    def __init__(self, spacing: float = 0.05, initial_tiles: int = 64,
                 max_bytes: int = MAX_SOIL_BYTES, step_tiles: int = 36) -> None:
        self.spacing = check_range("grid spacing", spacing, 0.005, 0.5, unit="m")
        self._initial_tiles = max(int(initial_tiles), 4)
        # Room for the pool to double to at least 4 x the ``step_tiles`` that one step may
        # need (the four wheels' boxes; 36 at the default spacing, 1,024 at 0.005 m):
        # eviction keeps half of it, leaving that many free. (At the limit the largest pool
        # reachable by doubling is over half of it.)
        least = max(128, 2 * self._initial_tiles, 4 * int(step_tiles))
        self.max_bytes = int(check_range("max_bytes", max_bytes, self._bytes_for(least),
                                         None, unit="bytes"))
        self.evicted_tiles = 0
        self.reset()

    @staticmethod
    def _bytes_for(tiles: int) -> int:
        """Storage of a pool of ``tiles`` tiles with its hash table (4 slots per tile)."""
        return tiles * (TILE_NODES * N.SIZE * 8 + 4 * 16)

    def reset(self) -> None:
        """Forget every deformation: a fresh, flat soil."""
        self.evicted_tiles = 0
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

    def make_room(self, x: float, y: float) -> None:
        """Room for new tiles near (x, y) [m], the vehicle: double the storage if that stays
        within ``max_bytes``, else forget the half of the tiles farthest from (x, y)."""
        if self._bytes_for(2 * self.data.shape[0]) <= self.max_bytes:
            self.grow()
        else:
            self.evict_far(x, y, self.data.shape[0] // 2)

    def evict_far(self, x: float, y: float, keep: int) -> None:
        """Keep the ``keep`` tiles nearest to (x, y) [m] (compacted into the pool's first
        slots, the hash table rebuilt) and forget the others."""
        used = self.keys != EMPTY_KEY
        keys, slots = self.keys[used], self.slots[used]
        ti = keys >> 32
        tj = (keys & 0xFFFFFFFF).astype(np.uint32).view(np.int32).astype(np.int64)
        size = TILE * self.spacing
        d2 = ((ti + 0.5) * size - x) ** 2 + ((tj + 0.5) * size - y) ** 2
        order = np.argsort(d2, kind="stable")[:keep]
        order = order[np.argsort(slots[order], kind="stable")]  # by pool slot, ascending
        kept_keys, kept_slots = keys[order], slots[order]
        # in place and forward: the i-th kept slot is >= i, so no tile is overwritten before
        # it has moved (no temporary copy of the kept tiles)
        for i, slot in enumerate(kept_slots.tolist()):
            if slot != i:
                self.data[i] = self.data[slot]
        self.keys[:] = EMPTY_KEY
        self.slots[:] = -1
        _rehash(kept_keys, np.arange(len(order), dtype=np.int64), self.keys, self.slots)
        self.evicted_tiles += len(keys) - len(order)
        self.meta[META.TILES] = len(order)
        self.meta[META.HASH_USED] = len(order)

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
