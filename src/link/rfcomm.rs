//! The `rfcomm` link's transport: an RFCOMM socket opened directly through
//! BlueZ's Rust bindings (`bluer`), by the robot's address and channel, from
//! a named local adapter (one adapter keeps at most 7 classic links). It
//! shares the protocols and the link manager with the `serial` link.

use tokio::io::{AsyncReadExt, AsyncWriteExt};

use super::manager::{to_io_error as err, Connector, Transport};
use super::MacAddress;

/// Opens an RFCOMM stream to one robot.
#[derive(Debug, Clone)]
pub struct RfcommConnector {
    /// Robot address.
    pub address: MacAddress,
    /// RFCOMM channel (e-puck1: 1; e-puck2's UART channel: 2).
    pub channel: u8,
    /// Local adapter, e.g. `hci0`.
    pub adapter: String,
}

struct RfcommTransport(bluer::rfcomm::Stream);

#[async_trait::async_trait]
impl Transport for RfcommTransport {
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.0.write_all(bytes).await?;
        self.0.flush().await
    }

    async fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf).await
    }
}

#[async_trait::async_trait]
impl Connector for RfcommConnector {
    async fn connect(&self) -> std::io::Result<Box<dyn Transport>> {
        let session = bluer::Session::new().await.map_err(err)?;
        let adapter = session
            .adapter(&self.adapter)
            .map_err(|e| err(format!("adapter {}: {e}", self.adapter)))?;
        adapter
            .set_powered(true)
            .await
            .map_err(|e| err(format!("adapter {}: {e}", self.adapter)))?;
        let local = adapter.address().await.map_err(err)?;
        let socket = bluer::rfcomm::Socket::new()?;
        socket.bind(bluer::rfcomm::SocketAddr::new(local, 0))?;
        let remote = bluer::rfcomm::SocketAddr::new(bluer::Address::new(self.address.0), self.channel);
        let stream = socket.connect(remote).await?;
        Ok(Box::new(RfcommTransport(stream)))
    }

    fn describe(&self) -> String {
        format!("rfcomm {} ch{} via {}", self.address, self.channel, self.adapter)
    }
}
