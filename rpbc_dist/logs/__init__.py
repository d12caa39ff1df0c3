"""MCAP logging: the writer, JSON encoding and schemas, the torn-file reader, recover, merge, survey
and the agent/netem record layouts."""
