import numpy as np

from scn.trainers.es import centered_ranks, mirrored_gradient


def test_centered_ranks_hand_computed():
    np.testing.assert_allclose(centered_ranks(np.array([10.0, -3.0, 7.0, 0.0, 100.0])),
                               [0.25, -0.5, 0.0, -0.25, 0.5])
    np.testing.assert_allclose(centered_ranks(np.array([[1.0, 4.0], [3.0, 2.0]])),
                               [[-0.5, 0.5], [1 / 6, -1 / 6]])


def test_centered_ranks_sum_to_zero_and_are_scale_free():
    x = np.random.default_rng(0).normal(size=101)
    r = centered_ranks(x)
    assert abs(r.sum()) < 1e-12 and r.min() == -0.5 and r.max() == 0.5
    np.testing.assert_array_equal(r, centered_ranks(1000 * x + 5))


def test_mirrored_gradient_points_along_true_gradient():
    # f(x) = -|x - target|^2 has gradient 2 (target - x); ES from x = 0 should point at target.
    rng = np.random.default_rng(0)
    n, h, sigma = 50, 500, 0.1
    target = rng.normal(size=n)
    theta = np.zeros(n)
    noise = rng.standard_normal((h, n))
    f = lambda x: -np.sum((x - target) ** 2, axis=-1)  # noqa: E731
    g = mirrored_gradient(noise, f(theta + sigma * noise), f(theta - sigma * noise))
    true = 2 * (target - theta)
    cosine = g @ true / (np.linalg.norm(g) * np.linalg.norm(true))
    assert cosine > 0.8


def test_mirrored_pair_with_equal_returns_contributes_nothing():
    noise = np.eye(3)
    g = mirrored_gradient(noise, np.array([1.0, 5.0, 2.0]), np.array([1.0, 0.0, 3.0]))
    # ranks over [1,1,5,0,2,3] (stable): 1->1, 1->2, 5->5, 0->0, 2->3, 3->4 ; /5 - 0.5
    r = np.array([1, 2, 5, 0, 3, 4]) / 5 - 0.5
    np.testing.assert_allclose(g, [(r[0] - r[1]) / 6, (r[2] - r[3]) / 6, (r[4] - r[5]) / 6])
