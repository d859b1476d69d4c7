using System;
using System.Collections.Concurrent;
using System.Linq;
using System.Threading;
using Bcssn.Sim.Protocol;
using Bcssn.Sim.Transport;
using NUnit.Framework;

namespace Bcssn.Sim.ZenohTests
{
    /// <summary>
    /// ZenohTransport against a real Zenoh router: the `bcssn-sim serve` that tests/test_unity_zenoh.py starts and
    /// names in BCSSN_ZENOH_ENDPOINT. Two transports (two client sessions) exchange samples through the router.
    /// </summary>
    [TestFixture]
    public class ZenohTransportTests
    {
        private static readonly TimeSpan Wait = TimeSpan.FromSeconds(10);

        private static string Endpoint
        {
            get
            {
                string endpoint = Environment.GetEnvironmentVariable("BCSSN_ZENOH_ENDPOINT");
                if (string.IsNullOrEmpty(endpoint)) Assert.Ignore("BCSSN_ZENOH_ENDPOINT is not set (tests/test_unity_zenoh.py sets it)");
                return endpoint;
            }
        }

        [Test]
        public void ALargeBinaryPayloadArrivesWhole()
        {
            // 1 MiB with every byte value: larger than a Zenoh batch, so it arrives fragmented and is reassembled.
            byte[] payload = Enumerable.Range(0, 1 << 20).Select(i => (byte)(i * 31 + (i >> 8))).ToArray();
            var received = new BlockingCollection<byte[]>();
            using (var publisher = new ZenohTransport(Endpoint))
            using (var subscriber = new ZenohTransport(Endpoint))
            using (subscriber.Subscribe("bcssn/v1/test/large", (key, bytes) => received.Add(bytes)))
            {
                byte[] got = PutUntilReceived(publisher, "bcssn/v1/test/large", payload, received);
                Assert.IsTrue(payload.SequenceEqual(got), "the payload changed on the way");
            }
        }

        [Test]
        public void TheServerAnswersTheHandshakeQuery()
        {
            using (var transport = new ZenohTransport(Endpoint))
            {
                byte[] reply = transport.Query(Keys.ServerInfo, Codec.Encode(new WorldHello { WorldId = "csharp-transport-test" }), Wait);
                Assert.IsNotNull(reply, "no reply from the server's info queryable");
                Assert.IsInstanceOf<ServerInfo>(Codec.Decode(reply));
            }
        }

        [Test]
        public void AQueryWithoutAQueryableEndsAtOnceWithoutAReply()
        {
            using (var transport = new ZenohTransport(Endpoint))
            {
                var clock = System.Diagnostics.Stopwatch.StartNew();
                Assert.IsNull(transport.Query("bcssn/v1/test/nobody", new byte[] { 1 }, TimeSpan.FromSeconds(30)));
                Assert.Less(clock.Elapsed.TotalSeconds, 25, "the query should end when Zenoh finds no queryable, not at the timeout");
            }
        }

        [Test]
        public void DeclarationsOutlivingTheTransportAreUndeclaredWithIt()
        {
            var transport = new ZenohTransport(Endpoint);
            IDisposable subscription = transport.Subscribe("bcssn/v1/test/late", (key, bytes) => { });
            IDisposable token = transport.DeclareLivelinessToken("bcssn/v1/test/late/alive");
            transport.Dispose();
            subscription.Dispose();  // after the session closed: nothing left to undeclare, no crash
            token.Dispose();
            transport.Dispose();
            Assert.Throws<ObjectDisposedException>(() => transport.Put("bcssn/v1/test/late", new byte[] { 1 }));
        }

        [Test]
        public void AnInvalidKeyIsRefusedAndTheTransportKeepsWorking()
        {
            var received = new BlockingCollection<byte[]>();
            using (var transport = new ZenohTransport(Endpoint))
            using (var other = new ZenohTransport(Endpoint))
            {
                Assert.Throws<ZenohException>(() => transport.Put("bcssn//bad", new byte[] { 1 }));
                Assert.Throws<ZenohException>(() => transport.Subscribe("bcssn/#bad", (key, bytes) => { }));
                Assert.Throws<ZenohException>(() => transport.Query("bcssn/v1/test/a#b", new byte[] { 1 }, TimeSpan.FromSeconds(1)));
                using (other.Subscribe("bcssn/v1/test/after", (key, bytes) => received.Add(bytes)))
                    CollectionAssert.AreEqual(new byte[] { 7 }, PutUntilReceived(transport, "bcssn/v1/test/after", new byte[] { 7 }, received));
            }
        }

        /// <summary>Puts until the subscriber has it: a new subscription takes a moment to reach the router.</summary>
        private static byte[] PutUntilReceived(ZenohTransport publisher, string key, byte[] payload, BlockingCollection<byte[]> received)
        {
            DateTime deadline = DateTime.UtcNow + Wait;
            byte[] got;
            do
            {
                publisher.Put(key, payload);
                if (received.TryTake(out got, TimeSpan.FromMilliseconds(200))) return got;
            } while (DateTime.UtcNow < deadline);
            Assert.Fail("nothing arrived on " + key + " within " + Wait.TotalSeconds + " s");
            return null;
        }
    }

    /// <summary>Stops zenoh-c's runtime after the last test, or mono would wait for its threads at exit.</summary>
    [SetUpFixture]
    public class ZenohRuntime
    {
        [TearDown]
        public void StopRuntime() { ZenohTransport.StopRuntime(); }
    }
}
