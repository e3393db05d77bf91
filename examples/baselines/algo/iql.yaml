# Implicit Q-Learning (TorchRL's IQLLoss; TorchRL's offline IQL settings)
name: iql
expectile: 0.7
temperature: 3.0
actor_lr: 3.0e-4       # sota-implementations/iql: one Adam per network, lr 3e-4 each
qvalue_lr: 3.0e-4
value_lr: 3.0e-4
