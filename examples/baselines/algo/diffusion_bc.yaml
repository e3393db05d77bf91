# TorchRL's diffusion policy: DiffusionActor (DDPM over the action given the observation; its own
# 2 x 256 SiLU score MLP, linear betas 1e-4 -> 0.02) trained by DiffusionBCLoss (epsilon MSE,
# Chi et al. 2023). Evaluated as the app evaluates every policy (DETERMINISTIC: the reverse chain
# from a zero latent without noise); actions projected onto the env's bounds (the actor's spec).
name: diffusion_bc
num_steps: 100          # DDPM steps N (Diffusion Policy's 100)
sample: false           # true: the reverse chain sampled from noise at evaluation (Diffusion Policy's)
