# CEM (TorchRL's CEMPlanner) in the imagined env of MPPI (the forward VAE M_f, dense goal reward),
# with MPPI's budget: the same horizon, iterations, candidates and elites.
name: cem
vae_hidden: 256
vae_latent: 32
kl_weight: 0.1
vae_steps: 3000
vae_batch_size: 64
vae_lr: 1.0e-3
planning_horizon: 10
optim_steps: 3
num_candidates: 64
top_k: 8
