# Values CLAIMED by ../shared/paper.tex, transcribed from its tables so that reports can
# show them next to ours. They are the paper's numbers, not measurements of this code;
# several are physically impossible on the paper's own road (T_EMV floor 200 m / 12 m/s
# = 16.7 s). Keys: table -> method -> column -> "mean ± std" or a number.
main:  # Table I (tab:main_results)
  nocontrol: {t_emv: 28.5±3.2, collision_pct: 2.3, traffic_efficiency: 0.82}
  maac: {t_emv: 22.1±2.8, t_corridor: 8.4±2.1, collision_pct: 0.8, traffic_efficiency: 0.75, sample_episodes: 3200}
  qmix: {t_emv: 21.3±2.5, t_corridor: 7.9±1.9, collision_pct: 1.2, traffic_efficiency: 0.76, sample_episodes: 3800}
  gnn-flat: {t_emv: 17.8±2.1, t_corridor: 5.2±1.3, collision_pct: 0.5, traffic_efficiency: 0.79, sample_episodes: 2400}
  gnn-mappo: {t_emv: 15.8±1.9, t_corridor: 4.1±1.1, collision_pct: 0.3, traffic_efficiency: 0.81, sample_episodes: 1800}
penetration:  # Table II (tab:cv_penetration), T_EMV [s]
  nocontrol: {cv0: 28.5±3.2, cv33: 28.5±3.2, cv67: 28.5±3.2, cv100: 28.5±3.2}
  maac: {cv33: 25.7±3.1, cv67: 20.8±2.6, cv100: 18.9±2.4}
  qmix: {cv33: 24.9±2.9, cv67: 20.1±2.3, cv100: 18.5±2.2}
  gnn-flat: {cv33: 20.3±2.5, cv67: 16.8±1.9, cv100: 15.3±1.7}
  gnn-mappo: {cv33: 18.2±2.1, cv67: 14.9±1.7, cv100: 14.2±1.5}
scalability:  # Table III (tab:scalability), T_EMV [s] at 67 % CV
  nocontrol: {light: 24.2±2.1, medium: 28.5±2.8, heavy: 32.7±3.5}
  maac: {light: 18.3±2.2, medium: 20.8±2.6, heavy: 26.9±3.1}
  qmix: {light: 17.9±2.0, medium: 20.1±2.3, heavy: 25.8±2.9}
  gnn-flat: {light: 14.8±1.6, medium: 16.8±1.9, heavy: 20.5±2.3}
  gnn-mappo: {light: 13.2±1.4, medium: 14.9±1.7, heavy: 18.3±2.0}
ablation:  # Table IV (tab:ablation), medium difficulty
  gnn-mappo: {t_emv: 15.8±1.9, t_corridor: 4.1±1.1, collision_pct: 0.3}
  gnn-flat: {t_emv: 17.8±2.1, t_corridor: 5.2±1.3, collision_pct: 0.5}
  no-edge: {t_emv: 18.5±2.3, t_corridor: 5.8±1.5, collision_pct: 0.7}
  gcn: {t_emv: 19.2±2.6, t_corridor: 6.1±1.7, collision_pct: 0.8}
  mlp: {t_emv: 22.1±2.8, t_corridor: 8.4±2.1, collision_pct: 0.8}
  no-curriculum: {t_emv: 17.3±2.2, t_corridor: 4.8±1.3, collision_pct: 0.6}
  no-gae: {t_emv: 16.9±2.1, t_corridor: 4.6±1.2, collision_pct: 0.4}
  trpo: {t_emv: 16.2±2.0, t_corridor: 4.3±1.2, collision_pct: 0.4}
  no-smoothness: {t_emv: 16.1±2.1, t_corridor: 4.2±1.2, collision_pct: 0.7}
  no-efficiency: {t_emv: 15.9±2.0, t_corridor: 4.1±1.1, collision_pct: 0.5}
  high-safety: {t_emv: 16.8±1.8, t_corridor: 4.6±1.1, collision_pct: 0.1}
generalization:  # Tables V-VII (tab:gen_density, tab:gen_length, tab:gen_speed), T_EMV [s]
  maac: {train: 22.1±2.8, density: 31.2±4.1, length: 35.7±4.3, speed: 19.8±2.6}
  qmix: {train: 21.3±2.5, density: 29.8±3.9}
  gnn-flat: {train: 17.8±2.1, density: 21.4±2.7}
  gnn-mappo: {train: 15.8±1.9, density: 18.7±2.3, length: 24.3±2.7, speed: 13.2±1.7}
compute:  # Table VIII (tab:computation)
  maac: {inference_ms: 3.2±0.4, train_h: 6.8, params: 850000}
  qmix: {inference_ms: 4.1±0.5, train_h: 8.2, params: 1120000}
  gnn-flat: {inference_ms: 5.7±0.7, train_h: 4.5, params: 1430000}
  gnn-mappo: {inference_ms: 6.8±0.8, train_h: 5.2, params: 1870000}
