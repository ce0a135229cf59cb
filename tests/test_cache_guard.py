"""The stale-kernel guard (``leakgym/physics/cache_guard.py``): numba's cache entries of the
physics modules go when any physics source changes, and stay otherwise."""

from __future__ import annotations

from pathlib import Path

from leakgym.physics import cache_guard


def _tree(tmp_path: Path):
    folder, cache = tmp_path / "physics", tmp_path / "physics" / "__pycache__"
    cache.mkdir(parents=True)
    (folder / "kernel.py").write_text("X = 1\n")
    (folder / "noise.py").write_text("Y = 2\n")
    entries = [
        "kernel._advance_one-264.py311.nbi",
        "kernel._advance_one-264.py311.1.nbc",
        "noise.splitmix64-28.py311.nbi",
    ]
    keep = ["kernel.cpython-311.pyc", "episode.step-10.py311.nbi"]  # bytecode; another folder's module
    for name in entries + keep:
        (cache / name).write_bytes(b"x")
    return folder, cache, entries, keep


def test_first_run_drops_entries_cached_before_the_guard(tmp_path):
    folder, cache, entries, keep = _tree(tmp_path)
    assert sorted(cache_guard.drop_stale(folder, cache)) == sorted(entries)
    assert sorted(p.name for p in cache.iterdir()) == sorted(keep + [cache_guard.DIGEST_FILE])
    assert (cache / cache_guard.DIGEST_FILE).read_text().strip() == cache_guard.sources_digest(folder)


def test_unchanged_sources_keep_the_cache_and_a_change_in_another_file_drops_it(tmp_path):
    folder, cache, entries, _ = _tree(tmp_path)
    cache_guard.drop_stale(folder, cache)
    for name in entries:  # numba compiles and caches again
        (cache / name).write_bytes(b"x")
    assert cache_guard.drop_stale(folder, cache) == []
    assert all((cache / name).exists() for name in entries)
    # A change to noise.py alone, which numba would not see in kernel.py's entries.
    (folder / "noise.py").write_text("Y = 3\n")
    assert sorted(cache_guard.drop_stale(folder, cache)) == sorted(entries)
    assert cache_guard.drop_stale(folder, cache) == []


def test_the_package_stores_the_digest_of_its_physics_sources():
    folder = Path(cache_guard.__file__).resolve().parent
    cache = cache_guard.cache_folder(folder)
    assert cache is not None
    assert (cache / cache_guard.DIGEST_FILE).read_text().strip() == cache_guard.sources_digest(folder)
