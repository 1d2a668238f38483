//! Shared-memory IPC helpers over iceoryx2.
