"""The compiled loop's Householder QR on profile storage (gpcgen_la_qr, gpcgen_la_apply_qt).

The kernel applies each reflector to the later columns four, two or one at a time; every column
count from 1 to 12 takes each of those paths after every reflector. The reference is numpy's
LAPACK QR, independent of the C code: R is unique for a matrix of full column rank once its
diagonal is made non-negative, so the two factors agree to the perturbation bound of R
(Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., Theorem 19.4 and section 19.9):
||dR|| <= c cond(A) ||dA|| with backward errors ||dA|| <= gamma_mn ||A|| of both factorisations.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

EPS = np.finfo(float).eps

#: A driver on the library's own sources: reads m, n, the profile (row_end per column), A by
#: columns and b; prints the factor's upper triangle and Q^T b.
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "gpcgen_internal.h"

int main(void)
{
    int m, n, i, j;
    if (scanf("%d %d", &m, &n) != 2 || m < 1 || n < 1 || n > m) {
        return 2;
    }
    {
        gpcgen_real *M = malloc(sizeof(gpcgen_real) * (size_t)m * (size_t)n);
        gpcgen_real *b = malloc(sizeof(gpcgen_real) * (size_t)m);
        gpcgen_real *tau = malloc(sizeof(gpcgen_real) * (size_t)n);
        gpcgen_real *sign = malloc(sizeof(gpcgen_real) * (size_t)n);
        size_t *off = malloc(sizeof(size_t) * (size_t)n);
        int *row_end = malloc(sizeof(int) * (size_t)n);
        if (M == NULL || b == NULL || tau == NULL || sign == NULL || off == NULL || row_end == NULL) {
            return 3;
        }
        for (j = 0; j < n; ++j) {
            off[j] = (size_t)j * (size_t)m;
            if (scanf("%d", &row_end[j]) != 1) {
                return 2;
            }
        }
        for (i = 0; i < m * n; ++i) {
            if (scanf("%lf", &M[i]) != 1) {
                return 2;
            }
        }
        for (i = 0; i < m; ++i) {
            if (scanf("%lf", &b[i]) != 1) {
                return 2;
            }
        }
        gpcgen_la_qr(n, M, off, row_end, tau, sign);
        gpcgen_la_apply_qt(n, M, off, row_end, tau, sign, b);
        for (j = 0; j < n; ++j) {
            for (i = 0; i <= j; ++i) {
                printf("%.17g ", M[i + (size_t)j * (size_t)m]);
            }
        }
        printf("\n");
        for (i = 0; i < n; ++i) {
            printf("%.17g ", b[i]);
        }
        printf("\n");
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    from controllers.loop.build import C_DIR, LIBRARY_SOURCES
    from modelgen.cbuild import compile_program

    d = tmp_path_factory.mktemp("qr_driver")
    (d / "driver.c").write_text(DRIVER)
    return compile_program([d / "driver.c", *(C_DIR / s for s in LIBRARY_SOURCES)], d / "driver",
                           include=[C_DIR])


def _profile(rng, m: int, n: int) -> np.ndarray:
    """A non-decreasing row end per column, at least one row below the diagonal where there is one."""
    ends = np.sort(rng.integers(1, m + 1, n))
    return np.maximum(ends, np.minimum(np.arange(n) + 2, m))


def _run(driver, A: np.ndarray, row_end: np.ndarray, b: np.ndarray):
    m, n = A.shape
    words = [str(m), str(n), *(str(int(e)) for e in row_end), *(repr(float(x)) for x in A.ravel(order="F")),
             *(repr(float(x)) for x in b)]
    out = subprocess.run([str(driver)], input=" ".join(words), capture_output=True, text=True,
                         check=True).stdout.split("\n")
    tri = np.array(out[0].split(), dtype=float)
    R = np.zeros((n, n))
    k = 0
    for j in range(n):
        R[: j + 1, j] = tri[k: k + j + 1]
        k += j + 1
    return R, np.array(out[1].split(), dtype=float)


@pytest.mark.parametrize("n", range(1, 13))
def test_the_c_factor_is_lapacks_with_a_non_negative_diagonal(driver, n):
    rng = np.random.default_rng(100 + n)
    for trial in range(4):
        m = n + int(rng.integers(0, 14))
        row_end = _profile(rng, m, n) if trial % 2 else np.full(n, m)
        A = rng.standard_normal((m, n))
        A[np.arange(m)[:, None] >= row_end[None, :]] = 0.0     # zero below each column's profile
        b = rng.standard_normal(m)
        R, qtb = _run(driver, A, row_end, b)
        Q_ref, R_ref = np.linalg.qr(A)
        s = np.where(np.diag(R_ref) < 0.0, -1.0, 1.0)
        R_ref, qtb_ref = s[:, None] * R_ref, s * (Q_ref.T @ b)
        assert np.all(np.diag(R) >= 0.0)
        assert np.all(np.tril(R, -1) == 0.0)
        # both factorisations are backward stable (gamma_mn = m n eps, two of them); the
        # perturbation of R is at most cond(A) times that, and an order of magnitude of margin
        cond = np.linalg.cond(A)
        tol = 10.0 * 2.0 * m * n * EPS * cond
        assert np.linalg.norm(R - R_ref) <= tol * np.linalg.norm(A), (m, n, row_end)
        assert np.linalg.norm(qtb - qtb_ref) <= tol * np.linalg.norm(b), (m, n, row_end)


def test_a_column_already_triangular_takes_no_reflection(driver):
    """Zero entries below the diagonal (a profile ending at the diagonal's next row, filled with
    zeros) leave the column as it is, up to the sign of its row."""
    rng = np.random.default_rng(7)
    m, n = 9, 6
    A = np.triu(rng.standard_normal((m, n)))
    R, qtb = _run(driver, A, np.full(n, m), np.arange(m, dtype=float))
    s = np.where(np.diag(A) < 0.0, -1.0, 1.0)
    assert np.array_equal(R, s[:, None] * A[:n])                # exact: no arithmetic but signs
    assert np.array_equal(qtb, s * np.arange(n, dtype=float))
