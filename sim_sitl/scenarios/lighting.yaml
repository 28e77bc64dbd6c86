# lighting: the default walk, but the light changes from morning to evening at 20-26 s. The depth
# network's scale in the evening scene is set 15 % off here (beyond the paper's scenes) so Neo's VIP
# error passes tau = 0.30 m and dynamic recalibration (Algorithm 1) must refit (m, s).
extends: default
description: AM_Simple -> PM_Complex lighting change that forces a Neo recalibration
world:
  lighting:
    - {t_s: 0.0, scene: AM_Simple}
    - {t_s: 20.0, scene: PM_Complex, transition_s: 6.0}
perception:
  depth:
    scenes:
      PM_Complex: {scale: 4.6}
expect:
  outcome: completed
  min_recalibrations: 1
