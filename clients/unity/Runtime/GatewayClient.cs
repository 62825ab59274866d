// A client of `hapticalign gateway ws` with System.Net.WebSockets.ClientWebSocket: no native
// plugin, so it runs wherever .NET does, HoloLens 2 (UWP, ARM64) included. Frames are JSON text
// (docs/clients.md); received frames wait in a queue for the main thread.
using System;
using System.Collections.Concurrent;
using System.IO;
using System.Net.WebSockets;
using System.Text;
using System.Threading;
using System.Threading.Tasks;

namespace HapticAlign
{
    public sealed class GatewayClient : IDisposable
    {
        readonly ClientWebSocket ws = new ClientWebSocket();
        readonly ConcurrentQueue<string> inbox = new ConcurrentQueue<string>();
        readonly SemaphoreSlim sendLock = new SemaphoreSlim(1, 1);
        readonly CancellationTokenSource cts = new CancellationTokenSource();

        /// <summary>Samples skipped because the previous send had not finished (a slow link).</summary>
        public long Skipped { get; private set; }
        /// <summary>Why the gateway closed the connection (a wrong token is an HTTP 401 at connect).</summary>
        public string CloseReason { get; private set; }
        public bool IsOpen { get { return ws.State == WebSocketState.Open; } }

        /// <summary>Connects to e.g. ws://192.168.1.20:8780/ with the station's token (a header, never
        /// in the URL, so it stays out of logs).</summary>
        public async Task ConnectAsync(Uri uri, string token)
        {
            if (!string.IsNullOrEmpty(token))
                ws.Options.SetRequestHeader("Authorization", "Bearer " + token);
            await ws.ConnectAsync(uri, cts.Token);
            var _ = ReceiveLoop();
        }

        /// <summary>Sends one frame; false (and counted) when the previous send is still in flight.</summary>
        public bool TrySend(string frame)
        {
            if (!IsOpen || !sendLock.Wait(0))
            {
                Skipped++;
                return false;
            }
            var bytes = Encoding.UTF8.GetBytes(frame);
            ws.SendAsync(new ArraySegment<byte>(bytes), WebSocketMessageType.Text, true, cts.Token)
              .ContinueWith(t => sendLock.Release());
            return true;
        }

        public bool TryReceive(out string frame)
        {
            return inbox.TryDequeue(out frame);
        }

        async Task ReceiveLoop()
        {
            var buffer = new byte[64 * 1024];
            var message = new MemoryStream();
            try
            {
                while (ws.State == WebSocketState.Open)
                {
                    var r = await ws.ReceiveAsync(new ArraySegment<byte>(buffer), cts.Token);
                    if (r.MessageType == WebSocketMessageType.Close)
                    {
                        CloseReason = ws.CloseStatus + " " + ws.CloseStatusDescription;
                        break;
                    }
                    message.Write(buffer, 0, r.Count);
                    if (r.EndOfMessage)
                    {
                        inbox.Enqueue(Encoding.UTF8.GetString(message.ToArray()));
                        message.SetLength(0);
                    }
                }
            }
            catch (Exception e)
            {
                CloseReason = e.Message;
            }
        }

        public void Dispose()
        {
            cts.Cancel();
            ws.Dispose();
        }
    }
}
