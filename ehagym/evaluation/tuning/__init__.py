r"""Equal-effort tuning of a controller on Optuna: ``ehagym tune``.

Every controller is tuned by the same procedure for a sensor setting: one objective
(:mod:`~ehagym.evaluation.tuning.objective`) on one fixed set of training plants of
``ehagym/HydraulicArm-v0`` (:mod:`~ehagym.evaluation.tuning.plants`), one seeded sampler (Optuna's
TPE), a log-uniform box per law, named by its declaration (the paper's laws ship theirs in
``configs/tuning/<law>.yaml``; :mod:`~ehagym.evaluation.tuning.box`), the same trial budget
(:mod:`~ehagym.evaluation.tuning.study`), and a re-score of the best trials on held-out plants from
which the winner is taken (:mod:`~ehagym.evaluation.tuning.selection`). Every episode runs through
the harness's one episode loop, batched (:func:`ehagym.evaluation.episode.run_batch`: each ask/tell
batch's trials x training plants, and each re-score, as vector envs whose compiled laws carry every
trial's gains per env) and its metrics (:mod:`ehagym.evaluation.metrics`), on one executor per
study (a persistent pool of local ``spawn`` processes, or Ray). The command and its outputs:
:mod:`~ehagym.evaluation.tuning.cli`.

The verdict protocol (``ehagym protocol``: restarted studies, a selection set, a final test, the
ranking rule) builds on the same parts: :mod:`~ehagym.evaluation.tuning.protocol`.

The parts import one way: ``plants`` <- ``box``, ``objective`` <- ``study``, ``selection`` <-
``cli``, ``protocol``.
"""
