import numpy as np
import pytest

from drrl_core.training.banks import BankCfg, PathBank


def test_bank_is_cached_and_reloaded(tmp_path):
    cfg = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=str(tmp_path))
    a = PathBank(cfg, steps=300)
    assert list(tmp_path.glob("*.npz"))  # written
    b = PathBank(cfg, steps=300)
    assert len(a) == 2 and a.kinds == ["figure8", "lissajous"] == b.kinds
    for pa, pb in zip(a.paths, b.paths, strict=True):
        for f in ("q", "qd", "qdd", "x_m", "x_ref_m"):
            np.testing.assert_array_equal(getattr(pa, f), getattr(pb, f))
    assert a.paths[0].num_steps == 300
    assert a.stacked("q").shape == (2, 300, 7) and a.stacked("q").dtype == np.float32


def test_bank_seed_changes_the_references(tmp_path):
    a = PathBank(BankCfg(seed=1, figure8=0, lissajous=1, cache_dir=None), steps=200)
    b = PathBank(BankCfg(seed=2, figure8=0, lissajous=1, cache_dir=None), steps=200)
    assert not np.allclose(a.paths[0].q, b.paths[0].q)


def test_empty_bank_is_refused():
    with pytest.raises(ValueError, match="at least one reference"):
        BankCfg(figure8=0, lissajous=0)


def test_a_bank_with_the_operator_families_solves_each_and_keys_its_cache_by_them(tmp_path):
    cfg = BankCfg(seed=3, figure8=0, lissajous=0, circle=1, reaches=1, spline=1, drag=1,
                  cache_dir=str(tmp_path))  # fmt: skip
    bank = PathBank(cfg, steps=250)
    assert bank.kinds == ["circle", "reaches", "spline", "drag"]
    (cache,) = tmp_path.glob("*.npz")
    assert "_c1_r1_s1_d1_" in cache.name
    # A bank of the paper's families keeps the cache name it had before the new families.
    assert BankCfg(seed=3).plan == ["figure8"] * 8 + ["lissajous"] * 24
    with pytest.raises(ValueError, match="negative"):
        BankCfg(reaches=-1)
