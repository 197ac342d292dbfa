"""telesdm.experiments: ``telesdm eval …``, the thesis' tables and the baselines that judge them.

``eval memory`` reproduces the SDM experiments of Ch. 5 (:mod:`.eval_memory`), ``eval
intention`` the intention experiments of Ch. 7 and benchmarks that do not saturate (operator
kinds, public human motion, many tasks; :mod:`.suite`) beside 1-NN DTW and Euclidean baselines
(:mod:`.eval_intention`).
"""
