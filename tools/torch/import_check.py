"""Checks `cfra import` against PyTorch's own reader.

  python3 tools/torch/import_check.py CHECKPOINT OURS.safetensors [--resave DIR]

Loads CHECKPOINT with `torch.load` (classes of the model's own code, which are not installed, replaced by a
bare `nn.Module`, so a whole pickled module loads without its authors' source), takes its state dict and
compares every tensor with OURS (names and values, exactly). With --resave, also writes the state dict in
both of PyTorch's formats, DIR/zip.pt and DIR/legacy.pt, for `cfra import` to read in turn.
"""

import argparse
import pickle

import torch
from safetensors.torch import load_file


class Stub(torch.nn.Module):
    pass


class Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if not (module.startswith("torch") or module.startswith("collections")):
            return Stub
        return super().find_class(module, name)


class PickleModule:
    Unpickler = Unpickler
    load = pickle.load


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("ours")
    ap.add_argument("--resave")
    args = ap.parse_args()
    obj = torch.load(args.checkpoint, pickle_module=PickleModule, weights_only=False, map_location="cpu")
    sd = obj.state_dict() if isinstance(obj, torch.nn.Module) else obj
    ours = load_file(args.ours)
    if set(sd) != set(ours):
        raise SystemExit(f"names differ: {sorted(set(sd) ^ set(ours))}")
    worst = max((sd[k].double() - ours[k].double()).abs().max().item() for k in sd if sd[k].numel())
    print(f"{len(sd)} tensors, max abs difference {worst}")
    if worst != 0:
        raise SystemExit("values differ")
    if args.resave:
        torch.save(sd, f"{args.resave}/zip.pt")
        torch.save(sd, f"{args.resave}/legacy.pt", _use_new_zipfile_serialization=False)


if __name__ == "__main__":
    main()
