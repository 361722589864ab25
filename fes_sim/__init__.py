"""The in-process simulation, without ROS: the closed-loop runner (``runner``, ``engine``), its
metrics and figures (``metrics``, ``plots``, ``animation``), the studies of the paper's claims
(``study``, ``claims``, ``pose_sweep``, ``sweep``), benchmarks (``bench``) and the CLIs
(``fes-sim``, ``fes-study``, ``fes-bench``).  Process management and the launcher live in
``fes_launch``."""
