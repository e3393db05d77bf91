# Conservative Q-Learning (TorchRL's CQLLoss, fixed alpha' = min_q_weight, no Lagrange)
name: cql
temperature: 1.0
min_q_weight: 5.0
