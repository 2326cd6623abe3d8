//! MCAP sessions: records, the writer thread, the reader.
