//! The `serial` link's transport: a tty (`/dev/rfcommN` bound by BlueZ, or a
//! USB cable) through `tokio-serial`, 8N1, no flow control.

use std::path::PathBuf;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPortBuilderExt;

use super::manager::{Connector, Transport};

/// Opens a serial device.
#[derive(Debug, Clone)]
pub struct SerialConnector {
    /// Device path.
    pub path: PathBuf,
    /// Baud rate.
    pub baud: u32,
}

struct SerialTransport(tokio_serial::SerialStream);

#[async_trait::async_trait]
impl Transport for SerialTransport {
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.0.write_all(bytes).await?;
        self.0.flush().await
    }

    async fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf).await
    }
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
        Ok(Box::new(SerialTransport(port)))
    }

    fn describe(&self) -> String {
        format!("serial {} @{}", self.path.display(), self.baud)
    }
}
