# Behaviour cloning (TorchRL's BCLoss, L2 on the dataset actions)
name: bc
