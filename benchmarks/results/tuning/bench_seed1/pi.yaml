# pi tuned by `ehagym tune` (setting bench, 200 trials, seed 1); study in pi.study.json
controller: pi
k_p: 96.21588554584527
k_i: 0.124509583424661
