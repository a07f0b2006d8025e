"""The weights of the VLC + sparse reward: reward = W_VLC * scaled critic reward + W_SPARSE * success.

The paper's (Appendix C.2): "the sparse reward, once obtained, should be able to override the dense
intermediate reward predictions", chosen over (0.01, 10), (0.1, 10) and (0.1, 20). Every default
that pays a VLC + sparse reward reads them here: the gymnasium wrapper, vlc-actor, vlc-bench rl and
the planner's critic+sparse objective."""

W_VLC = 1.0
W_SPARSE = 50.0
