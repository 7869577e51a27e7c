"""Linear probes: how much of a label a frozen representation holds, read off by one linear layer.

Features are standardised with the training split's mean and std, a softmax regression is fitted
by full-batch L-BFGS with a little weight decay, and top-1 accuracy is reported on held-out clips.
"""

from __future__ import annotations

import numpy as np
import torch


def linear_probe(train_x: np.ndarray, train_y: list, test_x: np.ndarray, test_y: list,
                 weight_decay: float = 1e-3, seed: int = 0) -> dict:
    """Top-1 accuracy of a linear classifier trained on (train_x, train_y), tested on (test_x, test_y)."""
    classes = sorted(set(train_y))
    index = {label: k for k, label in enumerate(classes)}
    unknown = set(test_y) - set(classes)
    if unknown:
        raise ValueError(f"test labels {sorted(unknown)} never occur in training")
    torch.manual_seed(seed)
    mean, std = train_x.mean(0), train_x.std(0) + 1e-6
    x_train = torch.as_tensor((train_x - mean) / std, dtype=torch.float32)
    x_test = torch.as_tensor((test_x - mean) / std, dtype=torch.float32)
    y_train = torch.tensor([index[y] for y in train_y])
    y_test = torch.tensor([index[y] for y in test_y])
    layer = torch.nn.Linear(x_train.shape[1], len(classes))
    optimizer = torch.optim.LBFGS(layer.parameters(), lr=0.5, max_iter=300, line_search_fn="strong_wolfe")

    def closure():
        optimizer.zero_grad()
        loss = torch.nn.functional.cross_entropy(layer(x_train), y_train) + weight_decay * layer.weight.pow(2).sum()
        loss.backward()
        return loss

    optimizer.step(closure)
    with torch.no_grad():
        predicted = layer(x_test).argmax(1)
    per_class = {label: float((predicted[y_test == k] == k).float().mean()) for label, k in index.items() if (y_test == k).any()}
    return {"top1": float((predicted == y_test).float().mean()), "per_class": per_class,
            "train_top1": float((layer(x_train).argmax(1) == y_train).float().mean()), "classes": classes}
