"""Reference predictions of the probe's decoder, from scikit-learn itself.

Called by tests/probe.rs as

    python ridge_reference.py DIR ROWS COLS TARGETS TEST_ROWS MAX_COMPONENTS ALPHA

with DIR holding x.f64 [ROWS, COLS], y.f64 [ROWS, TARGETS] and xt.f64
[TEST_ROWS, COLS] (raw little-endian float64, row-major). Fits
StandardScaler -> PCA(n_components=min(MAX_COMPONENTS, ROWS, COLS),
svd_solver="full") -> Ridge(alpha=ALPHA) on (x, y) and writes the predictions
for xt to DIR/pred.f64.
"""

import sys
from pathlib import Path

import numpy as np

try:
    from sklearn.decomposition import PCA
    from sklearn.linear_model import Ridge
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
except ImportError:
    sys.exit("scikit-learn is not installed in this virtualenv; run `make setup` (requirements.txt)")


def main() -> None:
    folder = Path(sys.argv[1])
    rows, cols, targets, test_rows, max_components = map(int, sys.argv[2:7])
    alpha = float(sys.argv[7])

    def read(name: str, shape: tuple) -> np.ndarray:
        return np.fromfile(folder / name, dtype="<f8").reshape(shape)

    x = read("x.f64", (rows, cols))
    y = read("y.f64", (rows, targets))
    xt = read("xt.f64", (test_rows, cols))
    decoder = make_pipeline(
        StandardScaler(),
        PCA(n_components=min(max_components, rows, cols), svd_solver="full"),
        Ridge(alpha=alpha),
    )
    decoder.fit(x, y)
    decoder.predict(xt).astype("<f8").tofile(folder / "pred.f64")


if __name__ == "__main__":
    main()
