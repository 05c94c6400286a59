"""The paper's published numbers (Tables 3–6), as printed, for tests and benchmarks.

Keys are the controller names of ``configs/paper.toml``. Table 4's PID(OPT) row is given
for both of the config's PID(OPT) controllers (ideal and N = 100 derivative). Tables 5 and 6
label their 5th column "PID (Z-N)" a second time; it is PID (T-L).
"""

#: Table 3: Kc (N/m), τI (s), τD (s); None where the action is absent
TABLE3 = {
    "P (Z-N)": (98500, None, None),
    "PI (Z-N)": (88650, 23.79, None),
    "PID (Z-N)": (118200, 14.27, 0.357),
    "PI (T-L)": (197000, 62.8, None),
    "PID (T-L)": (197000, 62.8, 0.453),
    "PID (OPT)": (19461, 40, 7.39),
}
#: Table 4: overshoot %, peak time s, rise time s, settling time s (None: "--"), ss error m
TABLE4 = {
    "P": (198.6, 9, 1.8, None, 0.0062),
    "PI(ZN)": (245.6, 10, 1.9, 90.5, 0),
    "PI(TL)": (400, 4, 0.8, 82.5, 0),
    "PID(ZN)": (340.4, 9, 1.3, 118.5, 0),
    "PID(TL)": (370, 6, 0.3, 59.5, 0),
    "PID(OPT)": (59, 0.5, 0.3, 4.5, 0),
    "PID(OPT) N=100": (59, 0.5, 0.3, 4.5, 0),
    "IMC": (74, 16.5, 8.5, 46, 0),
}
#: Table 5: ISE, IAE, ITSE, ITAE on scenario 1
TABLE5 = {
    "P": (0.239, 6.721, 6.355, 622.37),
    "PI(ZN)": (0.406, 5.692, 6.116, 139.4),
    "PI(TL)": (0.716, 6.532, 7.591, 121.13),
    "PID(ZN)": (0.780, 8.911, 13.551, 276.1),
    "PID(TL)": (0.592, 5.550, 5.386, 87.97),
    "PID(OPT)": (0.004, 0.138, 0.0012, 0.618),
    "IMC": (0.065, 2.126, 0.916, 38.39),
}
#: Table 6: the same on scenario 2
TABLE6 = {
    "P": (0.247, 6.899, 6.672, 631.44),
    "PI(ZN)": (0.413, 5.802, 6.424, 147.79),
    "PI(TL)": (0.720, 6.633, 7.895, 130.12),
    "PID(ZN)": (0.787, 8.879, 13.539, 274.39),
    "PID(TL)": (0.597, 5.693, 5.697, 99.77),
    "PID(OPT)": (0.0167, 0.967, 0.397, 31.01),
    "IMC": (0.079, 2.431, 1.348, 56.5),
}
