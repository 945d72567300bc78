# pi tuned by `ehagym tune` (setting encoder8bit, 200 trials, seed 0); study in pi.study.json
controller: pi
k_p: 104.32126798599964
k_i: 0.6326009748407992
