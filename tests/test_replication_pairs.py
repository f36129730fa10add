"""The verdict's repeated-pose search (``fitting/verdict.py:_close_pairs``, numpy) against
scipy's KD tree on poses clustered at the tolerance, and its count of distinct poses
against a connected-components count of the same pairs (scipy.sparse.csgraph)."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import isp_jax.fitting.verdict as verdict
from isp_jax.fitting.verdict import REPLICA_TOL_ARCSEC, _close_pairs, _replication_of


def _poses(rng, n, k):
    """``n`` poses in ``k`` coordinates: some repeat a few centres within about the
    tolerance, some sit on a coarse lattice (many share a coordinate exactly)."""
    centres = rng.uniform(0.0, 30.0, (max(n // 3, 1), k)).round(int(rng.integers(0, 2)))
    jitter = rng.uniform(-0.6, 0.6, (n, k)) * rng.integers(0, 2, (n, 1))
    return centres[rng.integers(0, len(centres), n)] + jitter


@pytest.mark.parametrize("chunk", [1 << 20, 7])  # one chunk, and many small ones
def test_close_pairs_are_the_kd_trees_and_the_distinct_poses_its_components(monkeypatch, chunk):
    monkeypatch.setattr(verdict, "_PAIRS_PER_CHUNK", chunk)
    rng = np.random.default_rng(34)
    for _ in range(60):
        n, k = int(rng.integers(2, 200)), int(rng.integers(1, 5))
        poses = _poses(rng, n, k)
        tree = cKDTree(poses).query_pairs(REPLICA_TOL_ARCSEC, p=np.inf, output_type="ndarray")
        first, second = _close_pairs(poses, REPLICA_TOL_ARCSEC)
        assert {tuple(sorted(p)) for p in zip(first.tolist(), second.tolist(), strict=True)} == {
            tuple(p) for p in np.sort(tree, axis=1).tolist()
        }
        found = _replication_of(poses)
        if not len(tree):
            assert found is None
            continue
        graph = coo_matrix((np.ones(len(tree)), tree.T), shape=(n, n))
        distinct = connected_components(graph, directed=False)[0]
        assert (found.n_readings, found.n_distinct) == (n, distinct)


def test_poses_exactly_the_tolerance_apart_repeat_and_farther_ones_do_not():
    at = np.array([[0.0, 0.0], [REPLICA_TOL_ARCSEC, 0.0], [10.0, 10.0]])
    assert (_replication_of(at).n_readings, _replication_of(at).n_distinct) == (3, 2)
    apart = np.array([[0.0, 0.0], [np.nextafter(REPLICA_TOL_ARCSEC, 2.0), 0.0]])
    assert _replication_of(apart) is None
