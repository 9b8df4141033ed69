"""Convert a checkpoint of the previous format: ``python scripts/convert_checkpoint.py PATH [OUT]``.

Checkpoints hold tensors and plain data only and every script loads them with ``torch.load(weights_only=True)``
(docs/checkpoints.md); one written before that (numpy values pickled in it) is refused with a line naming this
command. It loads PATH with ``weights_only=False``, which runs any code the file holds: run it only on files you
trust. Writes OUT (default: PATH itself), atomically. Body: ``lugre_torch.learning.checkpoint.convert_main``.
"""
import sys

from lugre_torch.learning.checkpoint import convert_main

if __name__ == "__main__":
    sys.exit(convert_main())
