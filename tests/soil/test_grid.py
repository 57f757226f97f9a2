import numpy as np

from ac2mpc.soil.grid import META, SoilGrid, find_or_add_tile, find_tile, tile_key


def test_hash_table_finds_what_it_stored_and_nothing_else():
    grid = SoilGrid(0.05, initial_tiles=8)
    rng = np.random.default_rng(1)
    tiles = {(int(a), int(b)) for a, b in rng.integers(-5000, 5000, size=(300, 2))}
    slots = {}
    for ti, tj in tiles:
        grid.ensure_free(1)
        keys, sl, data, meta = grid.state_arrays()
        slots[(ti, tj)] = find_or_add_tile(keys, sl, data, meta, tile_key(ti, tj))
    assert grid.tiles == len(tiles)
    assert sorted(slots.values()) == list(range(len(tiles)))  # pool slots are dense
    keys, sl, _, _ = grid.state_arrays()
    for (ti, tj), slot in slots.items():
        assert find_tile(keys, sl, tile_key(ti, tj)) == slot
    assert find_tile(keys, sl, tile_key(123456, -654321)) == -1


def test_full_storage_is_reported_not_overrun():
    grid = SoilGrid(0.05, initial_tiles=4)
    keys, sl, data, meta = grid.state_arrays()
    got = [find_or_add_tile(keys, sl, data, meta, tile_key(k, 0)) for k in range(6)]
    assert got[:4] == [0, 1, 2, 3] and got[4:] == [-2, -2]
    assert meta[META.TILES] == 4
