# pi tuned by `ehagym tune` (setting ideal, 200 trials, seed 0); study in pi.study.json
controller: pi
k_p: 110.60633479923384
k_i: 16.205871482022914
