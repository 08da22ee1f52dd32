"""The images tests/test_torch.py and its DDP worker score (not a test): eight images, each one truth
square and one predicted grasp, some on the truth and some off it, so that the accuracy is neither 0
nor 1."""

import numpy as np

import cfra


def images():
    predictions, truths = [], []
    for k in range(8):
        x, y = 100.0 + 10 * k, 80.0 + 5 * k
        truth = cfra.Grasp(x, y, 0.0, 40.0, 20.0).corners()[None]
        off = 0.0 if k % 3 else 35.0  # every third image's prediction misses
        predictions.append(np.array([[x + off, y, 0.05, 40.0, 20.0, 0.9]]))
        truths.append(truth)
    return predictions, truths
