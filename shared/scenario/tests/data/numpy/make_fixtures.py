"""Writes the .npy fixtures of tests/scenario/raster.rs with NumPy (run by hand, from this
directory: `python3 make_fixtures.py`; the files are checked in, so the tests need no NumPy).

Every array is 3 rows x 4 columns, values 0.25 + 0.5 * i in C order (i = 0..11), except
where the name says otherwise.
"""
import numpy as np

values = (np.arange(12) * 0.5 + 0.25).reshape(3, 4)

np.save("f4.npy", values.astype("<f4"))
np.save("f4_big_endian.npy", values.astype(">f4"))
np.save("u1.npy", np.arange(12, dtype=np.uint8).reshape(3, 4))
np.save("f8.npy", values.astype("<f8"))
np.save("f4_fortran.npy", np.asfortranarray(values.astype("<f4")))
with open("f4_v2.npy", "wb") as f:
    np.lib.format.write_array(f, values.astype("<f4"), version=(2, 0))
with open("f4_v3.npy", "wb") as f:
    np.lib.format.write_array(f, values.astype("<f4"), version=(3, 0))
np.save("f4_shape_12.npy", values.astype("<f4").reshape(12))
np.save("structured.npy", np.zeros((3, 4), dtype=[("a", "<f4"), ("b", "<u1")]))
