"""Environment-agnostic learning algorithms (PPO, DAgger+value, autoencoder, K-Means, curricula, backbones).

Everything here consumes the batched environment only through `vecenv.VecEnv` and named
observation groups; nothing imports `sim/`.
"""
