"""The Hugging Face Hub: repo ids and errors (access), dataset pushes, model repos and cards, push and pull."""
