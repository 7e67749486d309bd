"""The flight wing: quadrotor dynamics (eqs. 18-20), the paper's cascade controller (eqs. 25-34)
and the SIMD kernel that runs both for many drones at once."""
