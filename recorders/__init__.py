"""The bbs log format: protobuf schemas, the MCAP recorder sink and the log reader."""
