# TD3+BC (TorchRL's TD3BCLoss; Fujimoto & Gu's alpha 2.5, target policy smoothing 0.2 / 0.5)
name: td3bc
alpha: 2.5
policy_noise: 0.2
noise_clip: 0.5
actor_lr: 3.0e-4       # sota-implementations/td3_bc: separate actor and critic Adam (eps 1e-4),
critic_lr: 3.0e-4      # the actor and the targets every policy_delay critic updates
adam_eps: 1.0e-4
policy_delay: 2
