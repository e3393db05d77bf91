# Implicit Q-Learning (TorchRL's IQLLoss; TorchRL's offline IQL settings)
name: iql
expectile: 0.7
temperature: 3.0
