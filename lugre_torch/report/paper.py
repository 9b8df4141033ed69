"""The paper's published numbers (Tables 2-5) that results.md sets beside ours."""

# the paper's numbers: (without, with, reduction %) in mm/s
PAPER = {
    "table2_3": {
        "start": {"emax": (6.98, 4.55, 34.87), "erms": (8.98, 4.16, 53.71)},
        "reversal_1": {"emax": (2.44, 1.25, 48.67), "erms": (1.66, 0.35, 79.11)},
        "reversal_2": {"emax": (2.07, 0.91, 55.82), "erms": (1.08, 0.10, 90.90)},
    },
    "table4": {"start": {"emax": (4.61, 2.09, 54.64), "erms": (2.86, 0.69, 75.54)}},
    "table5": {"reversal": {"emax": (3.82, 1.31, 65.75), "erms": (4.47, 0.53, 88.05)}},
}
