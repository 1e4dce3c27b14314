# Curriculum stage 2 / "moderate" density: 9-12 vehicles, rho 0.33-0.67.
scenario: paper             # the paper's road: these presets are its traffic levels
vehicles: 9-12
cv_rate: 0.33-0.67
