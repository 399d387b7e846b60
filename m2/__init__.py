"""m2: the command-line surface of M²-Miner.  The libraries (m2store, miner, recycler,
trainer) never import click; this package is thin glue that opens a store, calls them and
formats the output."""
