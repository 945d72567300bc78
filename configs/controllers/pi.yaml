# PI baseline, section IV of the paper (SI units: V/m, V/(m s)). The paper's gains, unchanged.
k_p: 100.0
k_i: 15.0
anti_windup: true
