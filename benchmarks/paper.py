"""The paper's values, typed in once (Guo et al., Drones 2025): what
:mod:`benchmarks.claims` compares the simulation with and what Table 1
(:mod:`benchmarks.figures.table1_box`) shows beside the simulated box."""

PAPER_TABLE1 = {  # Guo et al. 2025, Table 1 and Sec. 4.3 (first frame at 51 m)
    "corners_px": ((27.36, 12.77), (39.31, 12.26), (39.65, 20.06), (27.70, 20.57)),
    "center_px": (33.51, 16.42),
    "w_px": 11.94,
    "h_px": 7.81,
    "range_m": 51.0,
    "size_mm": (298.9, 195.5),
}
PAPER_ELF4_MM = {"body": (289.5, 180.0), "deployed": (490.0, 194.0)}  # Sec. 4.3, Fig. 21
