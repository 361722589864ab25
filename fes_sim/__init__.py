"""The in-process simulation, without ROS: the closed-loop runner (``runner``, ``engine``), its
metrics and figures (``metrics``, ``plots``, ``animation``), the studies of the paper's claims
(``cases``: one run of a case; ``study``, ``claims``, ``pose_sweep``, ``buckle_scan``, ``sweep``), benchmarks (``bench``) and the CLIs
(``fes-sim``, ``fes-study``, ``fes-bench``).  Process management and the launcher live in
``fes_launch``."""
