"""The numbers of the paper's Tables I-V, transcribed from the paper text (Sec. IV), nothing computed.

Row names follow :func:`metacomp_lite.experiments.row_label`: ``L_f``, ``L_f(-)``, ``BML+OA``, ``DML+OA``, ...
(``(-)`` = no CoarseNet, ``+OA`` = online adaptation). Densities are fractions (``0.05`` = 5 %), conditions are
the VKITTI2 folder names (``clone``, ``fog``, ...). RMSE and MAE are in millimetres, iRMSE and iMAE in 1/km.

The paper's own (*) marks ("online adaptation brings no improvement") are kept in the ``*_STARS`` sets.

Known inconsistencies of the paper itself (kept as printed):

- Table III's 5 % / 5 % BML+OA cell is 1386.23, Table I's (h) BML+OA RMSE is 1388.43 (the other rows that
  the two tables share are equal).
- Table V's L_f+OA row prints 5491.30 for both Morning and Overcast (its Mean 5490.73 is consistent with it).
"""

from __future__ import annotations

import pandas as pd

from ..method.defaults import CONDITIONS

__all__ = ["METRICS", "TABLE_1", "TABLE_1_ROWS", "TABLE_1_LETTERS", "TABLE_2", "TABLE_2_ROWS", "TABLE_3",
           "TABLE_3_ROWS", "TABLE_3_STARS", "TRAIN_DENSITIES", "TEST_DENSITIES", "TABLE_4", "TABLE_4_ROWS",
           "TABLE_4_STARS", "TABLE_5", "TABLE_5_ROWS", "TABLE_5_MEAN", "TABLE_5_STD", "CONDITIONS",
           "TABLE_5_STD_DDOF", "FIG4_LABELS", "frame"]

METRICS = ("rmse", "mae", "irmse", "imae")  # the paper's column order in Tables I and II

# ----------------------------------------------------------------------------- Table I (VKITTI -> KITTI)
TABLE_1_ROWS = ["L_f(-)", "L_f(-)+OA", "BML(-)", "BML(-)+OA", "L_f", "L_f+OA", "BML", "BML+OA", "DML", "DML+OA"]
TABLE_1_LETTERS = dict(zip(TABLE_1_ROWS, "abcdefghij"))
TABLE_1: dict[str, dict[str, float]] = {
    "L_f(-)":    {"rmse": 3541.56, "mae": 1047.34, "irmse": 13.72, "imae": 5.59},
    "L_f(-)+OA": {"rmse": 3174.24, "mae": 938.06, "irmse": 11.29, "imae": 5.21},
    "BML(-)":    {"rmse": 3501.03, "mae": 875.27, "irmse": 14.51, "imae": 6.55},
    "BML(-)+OA": {"rmse": 3002.76, "mae": 834.48, "irmse": 10.86, "imae": 5.31},
    "L_f":       {"rmse": 1411.05, "mae": 474.63, "irmse": 5.07, "imae": 2.82},
    "L_f+OA":    {"rmse": 1401.89, "mae": 385.31, "irmse": 4.37, "imae": 1.93},
    "BML":       {"rmse": 1410.75, "mae": 440.45, "irmse": 4.50, "imae": 2.60},
    "BML+OA":    {"rmse": 1388.43, "mae": 354.23, "irmse": 4.16, "imae": 1.83},
    "DML":       {"rmse": 1378.46, "mae": 505.30, "irmse": 5.23, "imae": 3.02},
    "DML+OA":    {"rmse": 1346.64, "mae": 336.95, "irmse": 4.47, "imae": 1.72},
}

# ----------------------------------------------------------------------------- Table II (VOID -> KITTI)
TABLE_2_ROWS = ["L_f", "L_f+OA", "BML", "BML+OA", "DML", "DML+OA"]
TABLE_2: dict[str, dict[str, float]] = {
    "L_f":    {"rmse": 9983.87, "mae": 5659.48, "irmse": 174.20, "imae": 16.61},
    "L_f+OA": {"rmse": 2889.20, "mae": 1840.36, "irmse": 138.42, "imae": 15.78},
    "BML":    {"rmse": 3805.99, "mae": 2438.95, "irmse": 11.09, "imae": 8.49},
    "BML+OA": {"rmse": 1529.26, "mae": 576.17, "irmse": 5.50, "imae": 2.77},
    "DML":    {"rmse": 1453.06, "mae": 474.67, "irmse": 4.90, "imae": 2.47},
    "DML+OA": {"rmse": 1376.50, "mae": 416.07, "irmse": 4.86, "imae": 1.93},
}

# ----------------------------------------------------------------------------- Table III (sparsity, RMSE)
TRAIN_DENSITIES = (0.01, 0.025, 0.05, 0.10)
TEST_DENSITIES = (0.01, 0.025, 0.05)
TABLE_3_ROWS = ["L_f", "L_f+OA", "BML+OA", "DML+OA"]
# TABLE_3[train_density][row][test_density] = RMSE (mm)
TABLE_3: dict[float, dict[str, dict[float, float]]] = {
    0.01: {
        "L_f":    {0.01: 1912.66, 0.025: 1572.61, 0.05: 1418.42},
        "L_f+OA": {0.01: 1919.99, 0.025: 1570.21, 0.05: 1404.78},
        "BML+OA": {0.01: 1883.60, 0.025: 1549.55, 0.05: 1397.79},
        "DML+OA": {0.01: 1863.69, 0.025: 1538.80, 0.05: 1393.47},
    },
    0.025: {
        "L_f":    {0.01: 1951.59, 0.025: 1602.79, 0.05: 1450.70},
        "L_f+OA": {0.01: 1916.43, 0.025: 1536.46, 0.05: 1387.48},
        "BML+OA": {0.01: 1893.19, 0.025: 1523.99, 0.05: 1366.94},
        "DML+OA": {0.01: 1825.23, 0.025: 1485.14, 0.05: 1343.39},
    },
    0.05: {
        "L_f":    {0.01: 1914.29, 0.025: 1571.83, 0.05: 1411.05},
        "L_f+OA": {0.01: 1907.37, 0.025: 1565.78, 0.05: 1401.89},
        "BML+OA": {0.01: 1893.65, 0.025: 1545.98, 0.05: 1386.23},
        "DML+OA": {0.01: 1879.72, 0.025: 1514.24, 0.05: 1346.64},
    },
    0.10: {
        "L_f":    {0.01: 2100.79, 0.025: 1663.79, 0.05: 1451.45},
        "L_f+OA": {0.01: 2096.97, 0.025: 1657.87, 0.05: 1440.37},
        "BML+OA": {0.01: 2010.10, 0.025: 1613.99, 0.05: 1420.03},
        "DML+OA": {0.01: 1954.44, 0.025: 1568.21, 0.05: 1397.40},
    },
}
# (train_density, row, test_density) cells the paper marks with (*)
TABLE_3_STARS: set[tuple[float, str, float]] = {(0.01, "L_f+OA", 0.01)}

# ----------------------------------------------------------------------------- Table IV (no CoarseNet, RMSE)
TABLE_4_ROWS = ["L_f(-)", "L_f(-)+OA", "BML(-)", "BML(-)+OA"]
# TABLE_4[row][train_density] = RMSE (mm) at test density 5 %
TABLE_4: dict[str, dict[float, float]] = {
    "L_f(-)":    {0.01: 12174.42, 0.025: 7476.42, 0.05: 3541.56, 0.10: 2994.40},
    "L_f(-)+OA": {0.01: 12242.63, 0.025: 6535.89, 0.05: 3174.24, 0.10: 2866.24},
    "BML(-)":    {0.01: 13887.81, 0.025: 12406.19, 0.05: 3501.03, 0.10: 3217.22},
    "BML(-)+OA": {0.01: 14134.00, 0.025: 12427.32, 0.05: 3002.76, 0.10: 2714.95},
}
TABLE_4_STARS: set[tuple[str, float]] = {("L_f(-)+OA", 0.01), ("BML(-)+OA", 0.01), ("BML(-)+OA", 0.025)}

# ----------------------------------------------------------------------------- Table V (KITTI -> VKITTI Scene01)
# CONDITIONS (the columns of Table V, in the paper's order) is metacomp_lite.method.defaults.CONDITIONS.
TABLE_5_ROWS = ["L_f", "L_f+OA", "BML+OA", "DML+OA"]
TABLE_5: dict[str, dict[str, float]] = {
    "L_f":    {"clone": 5697.57, "fog": 5702.62, "morning": 5695.82, "overcast": 5687.62, "rain": 5699.44,
               "sunset": 5699.83},
    "L_f+OA": {"clone": 5512.82, "fog": 5468.12, "morning": 5491.30, "overcast": 5491.30, "rain": 5471.56,
               "sunset": 5509.25},
    "BML+OA": {"clone": 5438.80, "fog": 5388.72, "morning": 5443.04, "overcast": 5421.45, "rain": 5392.77,
               "sunset": 5460.09},
    "DML+OA": {"clone": 5418.51, "fog": 5399.64, "morning": 5415.77, "overcast": 5408.48, "rain": 5403.31,
               "sunset": 5415.45},
}
TABLE_5_MEAN: dict[str, float] = {"L_f": 5697.15, "L_f+OA": 5490.73, "BML+OA": 5424.14, "DML+OA": 5410.19}
TABLE_5_STD: dict[str, float] = {"L_f": 5.20, "L_f+OA": 18.49, "BML+OA": 28.67, "DML+OA": 7.61}
# The paper's "Standard Deviation" column is the sample standard deviation over the six conditions
# (ddof=1): it reproduces all four printed values to 0.01, the population std (ddof=0) does not
# (e.g. L_f: 5.198 vs 4.745). Checked in tests/test_report.py.
TABLE_5_STD_DDOF = 1

# ----------------------------------------------------------------------------- Fig. 4 (qualitative)
FIG4_LABELS = ("L_f", "L_f+OA", "BML+OA", "DML+OA")  # its rows of predicted depth, below the image


def _pct(d: float) -> str:
    return f"{d * 100:g}%"


def frame(table: int) -> pd.DataFrame:
    """One paper table as a DataFrame (values as printed; no (*) marks, see the ``*_STARS`` sets).

    Args:
        table: 1-5.
    Returns:
        Table I/II: index = row names, columns ``rmse, mae, irmse, imae``.
        Table III: index = (training density, row), columns = test densities (fractions).
        Table IV: index = row names, columns = training densities.
        Table V: index = row names, columns = the six conditions, ``mean``, ``std``.
    """
    if table == 1:
        return pd.DataFrame.from_dict(TABLE_1, orient="index").loc[TABLE_1_ROWS, list(METRICS)]
    if table == 2:
        return pd.DataFrame.from_dict(TABLE_2, orient="index").loc[TABLE_2_ROWS, list(METRICS)]
    if table == 3:
        rows = {(tr, r): TABLE_3[tr][r] for tr in TRAIN_DENSITIES for r in TABLE_3_ROWS}
        df = pd.DataFrame.from_dict(rows, orient="index")[list(TEST_DENSITIES)]
        df.index = pd.MultiIndex.from_tuples(df.index, names=["train_density", "row"])
        return df
    if table == 4:
        return pd.DataFrame.from_dict(TABLE_4, orient="index").loc[TABLE_4_ROWS, list(TRAIN_DENSITIES)]
    if table == 5:
        df = pd.DataFrame.from_dict(TABLE_5, orient="index").loc[TABLE_5_ROWS, list(CONDITIONS)]
        df["mean"] = pd.Series(TABLE_5_MEAN)
        df["std"] = pd.Series(TABLE_5_STD)
        return df
    raise ValueError(f"paper table must be 1-5, got {table!r}")
