"""Evaluation metrics on cases with known answers."""

import numpy as np
import pytest

from minivista.metrics import diversity, fid, mean_interval, proportion_interval, mm_distance, r_precision, retrieval_ranks, style_recognition


def test_fid_of_identical_sets_is_zero_and_of_shifted_gaussians_is_known():
    rng = np.random.default_rng(0)
    real = rng.standard_normal((4000, 6))
    assert abs(fid(real, real)) < 1e-8
    assert abs(fid(real + np.array([3.0, 0, 0, 0, 0, 0]), real) - 9.0) < 1e-6   # a mean shift only
    # diagonal covariances: Tr(S_g + S_r - 2 sqrt(S_g S_r)) = sum (σ_g - σ_r)²
    scaled = real * np.array([2.0, 1, 1, 1, 1, 1])
    expected = (real[:, 0].std(ddof=1) * 2 - real[:, 0].std(ddof=1)) ** 2
    assert abs(fid(scaled, real) - expected) < 0.02
    with pytest.raises(ValueError, match="same D"):
        fid(real, real[:, :3])


def test_r_precision_is_perfect_for_matched_pairs_and_chance_when_shuffled():
    rng = np.random.default_rng(0)
    text = rng.standard_normal((3200, 8))
    motion = text + 0.01 * rng.standard_normal(text.shape)
    assert np.allclose(r_precision(text, motion), [1, 1, 1])
    shuffled = r_precision(text, motion[rng.permutation(len(motion))])
    assert np.allclose(shuffled, [1 / 32, 2 / 32, 3 / 32], atol=0.012)
    assert np.all(np.diff(shuffled) > 0)
    with pytest.raises(ValueError, match="at least 32"):
        r_precision(text[:10], motion[:10])


def test_mm_distance_diversity_and_sra():
    text = np.zeros((5, 2))
    motion = np.tile([3.0, 4.0], (5, 1))
    assert mm_distance(text, motion) == 5.0
    assert diversity(motion) == 0.0
    sra = style_recognition(np.array([0, 1, 1, 2]), np.array([0, 1, 2, 2]), ["a", "b", "c"])
    assert sra["top1"] == 0.75
    assert sra["per_style"]["c"] == {"top1": 0.5, "count": 2}


def test_mean_interval_is_students_t_with_n_minus_one_degrees_of_freedom():
    mean, half = mean_interval([1.0, 2.0, 3.0, 4.0])
    # t(0.975, 3) = 3.182446; the sample std of 1..4 is sqrt(5/3)
    assert mean == 2.5 and abs(half - 3.182446 * np.sqrt(5 / 3) / 2) < 1e-5
    assert abs(mean_interval([0.0, 1.0, 2.0])[1] - 4.302653 / np.sqrt(3)) < 1e-5  # three seeds: t(0.975, 2) = 4.30
    mean, half = mean_interval([7.0])
    assert mean == 7.0 and np.isnan(half)  # one seed gives no interval


def test_proportion_interval_is_wilsons_score_interval():
    # Newcombe (1998), Statistics in Medicine 17:857, Table I: 81 of 263 -> 0.2553 to 0.3662; 0 of 10 -> 0 to 0.2775
    low, high = proportion_interval(81 / 263, 263)
    assert abs(low - 0.2553) < 1e-4 and abs(high - 0.3662) < 1e-4
    low, high = proportion_interval(0.0, 10)
    assert low == 0.0 and abs(high - 0.2775) < 1e-4           # no successes still leaves room above
    assert proportion_interval(1.0, 10) == pytest.approx((1 - 0.2775, 1.0), abs=1e-4)   # symmetric
    assert np.diff(proportion_interval(0.5, 400))[0] < np.diff(proportion_interval(0.5, 100))[0]  # narrows with n
    with pytest.raises(ValueError, match="at least one trial"):
        proportion_interval(0.5, 0)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        proportion_interval(1.2, 10)


def test_diversity_never_pairs_a_motion_with_itself():
    assert diversity(np.array([[0.0, 0.0], [1.0, 0.0]]), pairs=50) == 1.0
    with pytest.raises(ValueError, match="at least 2"):
        diversity(np.zeros((1, 3)))


def test_retrieval_ranks_rank_each_pair_in_its_group_and_leave_the_leftover_out():
    rng = np.random.default_rng(0)
    text = rng.standard_normal((70, 8))
    ranks = retrieval_ranks(text, text + 0.01 * rng.standard_normal(text.shape))
    assert (ranks == -1).sum() == 6 and np.all(ranks[ranks >= 0] == 0)  # 70 = 2 groups of 32 + 6 left over
    shuffled = retrieval_ranks(text, text[rng.permutation(len(text))])
    assert shuffled.max() > 20 and abs(shuffled[shuffled >= 0].mean() - 15.5) < 4  # unrelated pairs: uniform ranks 0..31


def test_spearman_gives_tied_values_their_average_rank():
    from minivista.metrics import average_ranks, spearman
    assert average_ranks([0.969, 0.979, 0.99, 0.979, 0.979]).tolist() == [1, 3, 5, 3, 3]
    assert spearman([1, 2, 3, 4, 5], [10, 20, 30, 40, 50]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4, 5], [5, 4, 3, 2, 1]) == pytest.approx(-1.0)
    # a saturated sweep: ranking ties by position would call this a perfect rise (1.0)
    assert spearman([1, 2, 3, 4, 5], [0.896, 0.958, 0.979, 0.979, 0.99]) == pytest.approx(9.5 / 95 ** 0.5)
    assert spearman([1, 2, 3], [0.1 + 0.2, 0.3, 0.4]) == pytest.approx(0.866, abs=1e-3)  # 0.1 + 0.2 ties 0.3
    assert np.isnan(spearman([1, 2, 3], [0.99, 0.99, 0.99]))  # a flat sweep has no trend, rising or falling
