# Conservative Q-Learning (TorchRL's CQLLoss, fixed alpha' = min_q_weight, no Lagrange)
name: cql
temperature: 1.0
min_q_weight: 5.0
actor_lr: 3.0e-4       # sota-implementations/cql: actor_lr / critic_lr (alpha with the actor's)
critic_lr: 3.0e-4
alpha_lr: 3.0e-4
