# pi tuned by `ehagym tune` (setting ideal, 200 trials, seed 0); study in pi.study.json
controller: pi
k_p: 108.0253340653081
k_i: 0.06782744802694936
