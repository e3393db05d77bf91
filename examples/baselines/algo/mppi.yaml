# MPPI (TorchRL's MPPIPlanner) in an imagined env stepping the forward VAE M_f, dense goal reward.
name: mppi
vae_hidden: 256
vae_latent: 32
kl_weight: 0.1
vae_steps: 3000
vae_batch_size: 64
vae_lr: 1.0e-3
temperature: 1.0
planning_horizon: 10
optim_steps: 3
num_candidates: 64
top_k: 8
