"""isac_common.accel.blas_threads: the OpenBLAS thread count inside and after the context."""
import numpy as np
import scipy.linalg

from isac_common.accel import _openblas_handles, blas_threads


def test_blas_threads_limits_and_restores_every_openblas():
    scipy.linalg.svd(np.eye(3))                       # scipy's own OpenBLAS is loaded too
    handles = _openblas_handles()
    assert handles, 'numpy/scipy wheels bundle OpenBLAS: its thread functions must be found'
    before = [int(g()) for g, _ in handles]
    with blas_threads(1):
        assert [int(g()) for g, _ in handles] == [1] * len(handles)
        # results inside are the ordinary ones (only the thread count changed)
        a = np.random.default_rng(0).standard_normal((300, 40))
        s = scipy.linalg.svd(a, compute_uv=False)
    np.testing.assert_allclose(s, np.sqrt(np.linalg.eigvalsh(a.T @ a))[::-1], rtol=1e-10)
    assert [int(g()) for g, _ in handles] == before
