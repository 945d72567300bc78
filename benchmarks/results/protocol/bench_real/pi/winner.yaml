# pi: the verdict protocol's winner in setting bench_real (restart 1, slot 78; 3 restarts x 100 trials; selection J 6.01197 on 96 plants)
controller: pi
k_p: 125.64372829710304
k_i: 6.5990549506886484
