# Tolerances of a grasp: it succeeds when the width at rest lies within
# [width - inner, width + outer].
float64 inner  # [m]
float64 outer  # [m]
