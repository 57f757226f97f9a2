import numpy as np
import pytest

from ac2mpc.soil.grid import META, N, SoilGrid, find_or_add_tile, find_tile, tile_key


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


def test_eviction_keeps_the_nearest_tiles_with_their_contents():
    grid = SoilGrid(0.05, initial_tiles=64)
    keys, slots, data, meta = grid.state_arrays()
    # 20 tiles along x (tile side 16 x 0.05 = 0.8 m); node (0, 0) of each holds its index
    for ti in range(20):
        slot = find_or_add_tile(keys, slots, data, meta, tile_key(ti, 0))
        data[slot, 0, N.LEVEL] = -float(ti)
    grid.evict_far(x=15.5 * 0.8, y=0.4, keep=8)  # the vehicle over tile 15
    assert grid.tiles == 8 and grid.evicted_tiles == 12
    kept = sorted(ti for ti in range(20)
                  if find_tile(grid.keys, grid.slots, tile_key(ti, 0)) >= 0)
    assert kept == [11, 12, 13, 14, 15, 16, 17, 18]  # the 8 nearest to tile 15
    for ti in kept:  # moved with their contents
        assert grid.node(ti * 16, 0)[N.LEVEL] == -float(ti)
    assert grid.node(0, 0)[N.LEVEL] == 0.0  # forgotten: fresh soil


def test_soil_storage_stays_bounded_and_a_drive_away_is_unchanged():
    """A small bound (256 tiles) on a 300 m straight drive: the storage never passes it, far
    tiles are forgotten, and since the vehicle never returns the run is bit-identical to one
    with unbounded storage (the tiles under and near the wheels are always kept)."""
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    bound = SoilGrid._bytes_for(256)
    runs = []
    for max_bytes in (bound, 2**34):
        plant = Plant(PRESETS["terrain-1"], max_soil_bytes=max_bytes)
        m = plant.reset()
        peak = 0
        while m.x < 300.0:
            m = plant.step(1.0, 0.0)
            peak = max(peak, plant.grid.nbytes)
        runs.append((plant.state.copy(), peak, plant.grid.evicted_tiles))
    (bounded, peak, evicted), (free, free_peak, free_evicted) = runs
    # about 4.5 new tiles per metre: some 1,300 in 300 m, of which all but the last ~200
    assert peak <= bound < free_peak and evicted > 500 and free_evicted == 0
    assert np.array_equal(bounded, free)


@pytest.mark.slow
def test_fifty_km_stay_within_the_default_bound():
    from ac2mpc.soil.grid import MAX_SOIL_BYTES
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    plant = Plant(PRESETS["terrain-1"])
    m = plant.reset()
    while m.x < 50_000.0:
        m = plant.step(1.0, 0.0)
        assert plant.grid.nbytes <= MAX_SOIL_BYTES
    assert plant.grid.evicted_tiles > 100_000
