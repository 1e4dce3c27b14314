# Curriculum stage 3 / "heavy" density: 12-18 vehicles, rho 0-0.33.
scenario: paper             # the paper's road: these presets are its traffic levels
vehicles: 12-18
cv_rate: 0.0-0.33
