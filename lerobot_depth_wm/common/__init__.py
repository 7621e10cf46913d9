"""Small pieces every layer uses: errors, output-folder safety, pretrained-folder checks, flag types, JSON,
the video backend, torch.distributed helpers. Nothing here imports another part of the package."""
