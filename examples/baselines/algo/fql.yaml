# Flow Q-Learning (Park, Li & Levine 2025; TorchRL's FQLLoss, FlowMatchingPolicy, OneStepPolicy):
# a behaviour flow policy (Euler, flow_steps), a one-step policy distilled from it with weight alpha
# and pushed up the mean of two critics, one Adam for all (the paper's lr 3e-4, batch 256), the
# critics' targets by Polyak averaging (optim.tau). The evaluated policy is the one-step actor.
name: fql
alpha: 10.0             # distillation weight (the paper's and TorchRL's default)
flow_steps: 10          # Euler steps of the flow policy (the paper's 10)
q_aggregation: mean     # target critics: mean (the paper's) | min
normalize_q_loss: false
