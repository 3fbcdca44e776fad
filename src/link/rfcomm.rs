//! The `rfcomm` link's transport: an RFCOMM socket opened directly through
//! BlueZ's Rust bindings (`bluer`), by the robot's address and channel, from
//! a named local adapter (one adapter keeps at most 7 classic links). It
//! shares the protocols and the link manager with the `serial` link.

use super::manager::{to_io_error as err, Connector, StreamTransport, Transport};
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
        Ok(Box::new(StreamTransport(stream)))
    }

    fn describe(&self) -> String {
        format!("rfcomm {} ch{} via {}", self.address, self.channel, self.adapter)
    }
}
