# pi: the verdict protocol's winner in setting bench (restart 0, slot 151; 5 restarts x 200 trials; selection J 15.0262 on 96 plants)
controller: pi
k_p: 442.81020529940236
k_i: 0.9559636238654817
