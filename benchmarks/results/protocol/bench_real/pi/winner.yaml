# pi: the verdict protocol's winner in setting bench_real (restart 2, slot 10; 3 restarts x 100 trials; selection J 5.10407 on 96 plants)
controller: pi
k_p: 233.89027951936265
k_i: 0.22317818421025995
