# Generalization scenario of the paper (Sec. IV-F): denser, longer, faster EMV.
vehicles: 20-25
road_length: 300.0
emv_speed: 15.0
cv_rate: 0.33-0.67
