#!/usr/bin/env bash
# The GIFs of README and docs/results.md: shipped agents on their own and larger bodies
# (deterministic, 300 steps, every 5th frame, 200x150, C MuJoCo under faithful physics).
set -euo pipefail
clip() { nervenet-jax render "$1" --env "$2" --steps 300 --every 5 --width 200 --height 150 \
    --out "docs/clips/$3.gif"; }
clip checkpoints/nervenet/CentipedeSix/seed3 CentipedeSix nervenet-CentipedeSix
clip checkpoints/nervenet/CentipedeSix/seed3 CentipedeTwenty nervenet-CentipedeSix-to-Twenty
clip checkpoints/nervenet/CentipedeSix/seed3 CentipedeForty nervenet-CentipedeSix-to-Forty
clip checkpoints/nervenet/SnakeThree SnakeSeven nervenet-SnakeThree-to-Seven
clip checkpoints/nervenet/CentipedeSix/seed3 CentipedeEight nervenet-CentipedeSix-to-Eight
clip checkpoints/treenet/CentipedeSix CentipedeEight treenet-CentipedeSix-to-Eight
