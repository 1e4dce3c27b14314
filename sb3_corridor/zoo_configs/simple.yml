# Curriculum stage 1 / "light" density of the paper (Sec. IV-A): 6-9 vehicles, rho 0.67-1.
scenario: paper             # the paper's road: these presets are its traffic levels
vehicles: 6-9
cv_rate: 0.67-1.0
