"""Writes the MAT-file golden inputs of server/tests/recording.rs with SciPy.

Generated once with SciPy 1.17.1 and NumPy (Python 3.11): `python3 make_golden.py` in this
folder. SciPy's `savemat` is an implementation of the MATLAB level-5 format independent of
the Rust crates piezolab uses, so reading these files checks the reader against it.
"""

import numpy as np
import scipy.io

T = [0.0, 0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.007]
U = [0.0, 1.5, -2.25, 3.125, 150.0, -150.0, 0.1, 1e-9]
Y = [-1.617432, -1.724243, -1.655579, -1.754761, 19.721985, -19.729614, 0.0, 2.5e-5]

# Double column vectors, uncompressed, next to variables of other types and shapes.
scipy.io.savemat(
    "double_columns.mat",
    {
        "t": np.array(T),
        "u": np.array(U),
        "y": np.array(Y),
        "note": "lab run 7",
        "meta": {"gain": 2.0},
        "m": np.arange(6.0).reshape(3, 2),
        "z": np.array([1 + 2j, 3 - 1j]),
        "one": np.array([1.0]),
        "u_nan": np.array([0.0, 1.0, np.nan, 2.0]),
        "t_gap": np.array([0.0, 0.001, 0.002, 0.004, 0.005, 0.006, 0.007, 0.008]),
        "t_back": np.array([0.0, 0.001, 0.002, 0.002, 0.004, 0.005, 0.006, 0.007]),
        "y_short": np.array(Y[:5]),
    },
    format="5",
    do_compression=False,
    oned_as="column",
)

# Row vectors of other numeric classes, compressed as MATLAB's default save does.
scipy.io.savemat(
    "mixed_rows_compressed.mat",
    {
        "t_ms": np.array([[1000.0 * t for t in T]], dtype=np.float32),
        "u": np.array([[0, 1, -2, 3, 150, -150, 7, -32768]], dtype=np.int16),
        "y": np.array([[0, 1, 2, 3, 4, 5, 6, 255]], dtype=np.uint8),
        "u_single": np.array([U], dtype=np.float32),
    },
    format="5",
    do_compression=True,
)

# An int32 vector (the class the `matfile` crate cannot read), compressed.
scipy.io.savemat(
    "int32_compressed.mat",
    {
        "t": np.array(T),
        "u": np.array([0, 1, -1, 2147483647, -2147483648, 7, 8, 9], dtype=np.int32),
        "y": np.array(Y),
    },
    format="5",
    do_compression=True,
)
