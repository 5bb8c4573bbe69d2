"""Reads the x, y, z of a binary little-endian PLY as written by `cambium convert` (numpy only)."""
import numpy as np

_TYPES = {"char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4",
          "uint": "<u4", "float": "<f4", "double": "<f8"}


def read_xyz(path):
    with open(path, "rb") as f:
        props, n = [], 0
        while True:
            line = f.readline().decode("ascii").strip()
            if line.startswith("format") and "binary_little_endian" not in line:
                raise SystemExit(f"{path}: expected binary_little_endian PLY")
            if line.startswith("element vertex"):
                n = int(line.split()[2])
            elif line.startswith("property"):
                _, t, name = line.split()
                props.append((name, _TYPES[t]))
            elif line == "end_header":
                break
        data = np.fromfile(f, dtype=np.dtype(props), count=n)
    return np.column_stack([data["x"], data["y"], data["z"]]).astype(np.float64)
