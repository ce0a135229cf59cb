"""Learned leak detection: LeakNet training and its evaluation against the baselines and the bound.

The inference side (the model, its checkpoints and ``TorchDetector``) lives in
``leakgym.learned`` so that environments can run a trained model without this package.
"""
