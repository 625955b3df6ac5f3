"""Reading and writing the 3D-POP dataset layout and its side files."""

from .dataset import read_sequence, resolve_sequence_dir, write_sequence
from .dataset_index import read_dataset
from .metadata import find_sequences, read_metadata, write_metadata
from .n6000 import read_n6000

__all__ = ["read_sequence", "write_sequence", "resolve_sequence_dir", "read_metadata",
           "write_metadata", "find_sequences", "read_n6000", "read_dataset"]
