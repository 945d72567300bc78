# pi tuned by `ehagym tune` (setting ideal, 200 trials, seed 0); study in pi.study.json
controller: pi
k_p: 100.0
k_i: 15.0
