# pi: the verdict protocol's winner in setting ideal (restart 4, slot 181; 5 restarts x 200 trials; selection J 16.1123 on 96 plants)
controller: pi
k_p: 438.9373768896437
k_i: 0.11822132629732775
