# Generalization scenario of the paper (Sec. IV-F): denser, longer, faster EMV.
scenario: paper             # the paper's road: these presets are its traffic levels
vehicles: 20-25
road_length: 300.0
emv_speed: 15.0
cv_rate: 0.33-0.67
