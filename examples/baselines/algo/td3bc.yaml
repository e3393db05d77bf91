# TD3+BC (TorchRL's TD3BCLoss; Fujimoto & Gu's alpha 2.5, target policy smoothing 0.2 / 0.5)
name: td3bc
alpha: 2.5
policy_noise: 0.2
noise_clip: 0.5
