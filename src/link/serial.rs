//! The `serial` link's transport: a tty (`/dev/rfcommN` bound by BlueZ, or a
//! USB cable) through `tokio-serial`, 8N1, no flow control.

use std::path::PathBuf;

use tokio_serial::{SerialPort, SerialPortBuilderExt};

use super::manager::{Connector, StreamTransport, Transport};

/// Opens a serial device.
#[derive(Debug, Clone)]
pub struct SerialConnector {
    /// Device path.
    pub path: PathBuf,
    /// Baud rate.
    pub baud: u32,
}

#[async_trait::async_trait]
impl Connector for SerialConnector {
    async fn connect(&self) -> std::io::Result<Box<dyn Transport>> {
        let port = tokio_serial::new(self.path.to_string_lossy(), self.baud)
            .data_bits(tokio_serial::DataBits::Eight)
            .parity(tokio_serial::Parity::None)
            .stop_bits(tokio_serial::StopBits::One)
            .flow_control(tokio_serial::FlowControl::None)
            .open_native_async()
            .map_err(|e| std::io::Error::other(format!("{}: {e}", self.path.display())))?;
        // Input queued before this open (late answers to an earlier
        // connection's commands, kept by the tty while another process held
        // it) would be paired with this connection's commands: a stale
        // battery answer would mark this connection's stop as lost. The
        // serialport crate flushes on open only on macOS.
        port.clear(tokio_serial::ClearBuffer::Input)
            .map_err(|e| std::io::Error::other(format!("{}: discarding stale input: {e}", self.path.display())))?;
        Ok(Box::new(StreamTransport(port)))
    }

    fn describe(&self) -> String {
        format!("serial {} @{}", self.path.display(), self.baud)
    }
}
